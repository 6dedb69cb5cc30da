"""Gradients through the whole rollout, and a twin experiment that recovers gas_alpha."""
import numpy as np
import jax.numpy as jnp
import pytest

from sph2p_jax import calibrate, config

SCENE = {
    "scene": {"dp": 0.04, "tank": [0.48, 0.32], "air": True,
              "water": [{"origin": [0.0, 0.0], "size": [0.16, 0.2]}]},
    "time": {"t_end": 0.06},
    "physics": {"gas_alpha": 0.3},
    "probes": {"pressure": [{"name": "P", "point": [0.48, 0.04]}]},
    "output": {"every": 0.01, "snapshot_every": 0.01},
}


def _cfg(**physics):
  raw = {k: dict(v) if isinstance(v, dict) else v for k, v in SCENE.items()}
  raw["physics"] = {**SCENE["physics"], **physics}
  raw["numerics"] = {"precision": "float64"}
  return config.validate(raw)


@pytest.fixture(scope="module")
def twin_data():
  """Synthetic data: the probe series of a run with gas_alpha = 0.3 (the truth)."""
  cfg = _cfg(gas_alpha=0.3)
  pb = calibrate.Problem(cfg, "P", [0.01, 0.06], [0.0, 0.0], None, ("gas_alpha",))
  _, _, values = pb.value_and_grad(jnp.asarray([calibrate.to_unconstrained("gas_alpha", 0.3)]))
  return pb.times, values


@pytest.fixture(scope="module")
def problem(twin_data):
  t, p = twin_data
  return calibrate.Problem(_cfg(), "P", t, p, None, ("gas_alpha", "delta"))


def test_gradients_match_central_differences(problem):
  theta = jnp.asarray([calibrate.to_unconstrained("gas_alpha", 0.22),
                       calibrate.to_unconstrained("delta", 0.08)])
  loss, grad, values = problem.value_and_grad(theta)
  assert np.all(np.isfinite(grad)) and np.all(np.isfinite(values)) and loss > 0
  for i in range(2):
    eps = 1e-4
    e = jnp.zeros(2).at[i].set(eps)
    fd = (problem.value_and_grad(theta + e)[0] - problem.value_and_grad(theta - e)[0]) / (2 * eps)
    assert grad[i] == pytest.approx(fd, rel=0.05), (i, grad[i], fd)


def test_twin_experiment_recovers_gas_alpha(twin_data):
  t, p = twin_data
  pb = calibrate.Problem(_cfg(), "P", t, p, None, ("gas_alpha",))
  best, history = calibrate.fit(pb, {"gas_alpha": 0.45}, iters=30, lr=0.1, log=lambda s: None)
  assert len(history) <= 31
  assert best["gas_alpha"] == pytest.approx(0.3, rel=0.05)
  assert min(r["loss"] for r in history) < 0.05 * history[0]["loss"]
  assert all(np.isfinite(r["grad_gas_alpha"]) for r in history)


def test_transforms_keep_parameters_in_range():
  for v in (1e-3, 0.5, 3.0):
    th = calibrate.to_unconstrained("gas_alpha", v)
    assert float(calibrate.to_physical("gas_alpha", jnp.asarray(th))) == pytest.approx(v, rel=1e-6)
  assert 0 < float(calibrate.to_physical("delta", jnp.asarray(-50.0))) < 1e-6
  assert 1 - 1e-6 < float(calibrate.to_physical("delta", jnp.asarray(50.0))) <= 1.0
