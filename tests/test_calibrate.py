"""Gradients through the whole rollout, and a twin experiment that recovers gas_alpha."""
import csv
import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import jax.numpy as jnp
import pytest

from sph2p_jax import calibrate, cli
from sph2p_jax.io import config

from helpers import tiny_dam_break

SCENE = tiny_dam_break(0.06, **{
    # The tiny twin runs on the sound speed and viscosity it was measured with before
    # 2026-12-17: with
    # the defaults since (c = 20 sqrt(gL), viscosity on all pairs) the tiny twin fit from
    # 0.45 stops at 0.330 (10 % off the truth 0.3) and the CLI's loss is flat in its window.
    # and on the paper's equal-B air (the default until 2026-12-17, fifth session): with
    # real air (the default since) this tank's air is 23.7 c_water instead of 12.45 (its
    # c_water is 14 m/s), the probe's loss flatter, and the twin fit from 0.45 stops at
    # 0.329 against the truth 0.3.
    "physics": {"gas_alpha": 0.3, "u_max": 0.0, "viscosity_form": "monaghan",
                "c_air_rule": "equal_b"},
    # The calibration machinery is checked on DBC walls, whose tiny-scene loss is smooth
    # (central differences agree at eps 1e-3, 1e-4, 1e-5). With the default mirror wall
    # (measured 2026-12-15) the same loss is not: central differences give -6.0e-4 /
    # -4.3e-4 / -2.5e-4 at those eps, and from 0.45 the twin fit climbs to 0.52 against
    # the truth 0.3 (gradient -0.22 at 0.45): issue 16's rough landscape at toy size.
    "walls": {"model": "dbc", "slip": "no_slip"},
})


def _cfg(**physics):
  raw = {k: dict(v) if isinstance(v, dict) else v for k, v in SCENE.items()}
  raw["physics"] = {**SCENE["physics"], **physics}
  raw["numerics"] = {"precision": "float64"}
  return config.validate(raw)


TIMES = np.arange(1, 7) * 0.01       # SCENE's output instants


def _theta(**values):
  return jnp.asarray([calibrate.to_unconstrained(n, v) for n, v in values.items()])


@pytest.fixture(scope="module")
def twin():
  """The twin problem in gas_alpha. Its data are the probe series of a run with
  gas_alpha = 0.3 (the truth), evaluated by this very Problem before it is pointed at
  them (``set_reference``): the truth and the fit share one scene set-up and one compile.
  The scene is the command line's (gas_alpha 0.45, the fits' start, ``_cli_files``): a
  Problem sizes its steps an instant by a forward run of its scene (76 here, 75 at 0.3),
  so the command-line tests' Problems compile the very programs of this one and load them
  from the session's compilation cache (tests/conftest.py) instead of compiling again."""
  pb = calibrate.Problem(_cfg(gas_alpha=0.45), "P", TIMES, np.zeros(len(TIMES)), None,
                         ("gas_alpha",))
  _, _, truth = pb.value_and_grad(_theta(gas_alpha=0.3))
  pb.set_reference(pb.times, truth)
  return pb


@pytest.fixture(scope="module")
def twin_data(twin):
  """Synthetic data: the probe series of a run with gas_alpha = 0.3 (the truth)."""
  return twin.times, twin.p_ref


@pytest.fixture(scope="module")
def problem(twin):
  """gas_alpha and delta against the twin data (the same scene set-up, its own compile)."""
  return twin.with_params(("gas_alpha", "delta"))


# central differences at (gas_alpha, delta) = (0.22, 0.08), in the unconstrained theta
FD_AT, FD_EPS = (0.22, 0.08), 1e-4


def _fd_rows():
  """The four points theta +- eps e_i of the central differences, as physical values
  (the landscape's candidates: one vmapped forward run with the landscape's own)."""
  theta = np.array([calibrate.to_unconstrained(n, v) for n, v in zip(("gas_alpha", "delta"), FD_AT)])
  rows = []
  for i in range(2):
    for sign in (1, -1):
      th = theta.copy()
      th[i] += sign * FD_EPS
      rows.append([float(calibrate.to_physical(n, jnp.asarray(th[j])))
                   for j, n in enumerate(("gas_alpha", "delta"))])
  return np.array(rows)


def test_gradients_match_central_differences(problem, landscape):
  theta = jnp.asarray([calibrate.to_unconstrained(n, v) for n, v in zip(problem.params, FD_AT)])
  loss, grad, values = problem.value_and_grad(theta)
  assert np.all(np.isfinite(grad)) and np.all(np.isfinite(values)) and loss > 0
  plus_minus = landscape[0][len(LANDSCAPE):]          # forward only, the landscape's vmap
  for i in range(2):
    fd = (plus_minus[2 * i] - plus_minus[2 * i + 1]) / (2 * FD_EPS)
    assert grad[i] == pytest.approx(fd, rel=0.05), (i, grad[i], fd)


def test_twin_experiment_recovers_gas_alpha(twin):
  # tol: the fit stops at a loss of 1e-6 (measured: iteration 5, gas_alpha 0.306); without
  # it Adam at this lr circles the truth (0.245-0.325) until iteration 30, best 0.3036
  best, history = calibrate.fit(twin, {"gas_alpha": 0.45}, iters=30, lr=0.1, tol=1e-6,
                                log=lambda s: None)
  assert len(history) <= 31
  assert best["gas_alpha"] == pytest.approx(0.3, rel=0.05)
  assert min(r["loss"] for r in history) < 0.05 * history[0]["loss"]
  assert all(np.isfinite(r["grad_gas_alpha"]) for r in history)
  # the tiny twin's gradient is smooth (DBC walls): the reliability report says so
  rel = calibrate.reliability(history, ("gas_alpha",), tol=1e-6)
  assert rel["noisy"] is False and rel["flat"] is False and rel["settled"] is True
  assert rel["warnings"] == []


def test_transforms_keep_parameters_in_range():
  for v in (1e-3, 0.5, 3.0):
    th = calibrate.to_unconstrained("gas_alpha", v)
    assert float(calibrate.to_physical("gas_alpha", jnp.asarray(th))) == pytest.approx(v, rel=1e-6)
  assert 0 < float(calibrate.to_physical("delta", jnp.asarray(-50.0))) < 1e-6
  assert 1 - 1e-6 < float(calibrate.to_physical("delta", jnp.asarray(50.0))) <= 1.0


LANDSCAPE = np.array([[0.1, 0.08], [0.3, 0.1], [0.6, 0.05]])


@pytest.fixture(scope="module")
def landscape(problem):
  """LANDSCAPE's three points and the central differences' four, one vmap."""
  return problem.landscape(np.vstack([LANDSCAPE, _fd_rows()]))


def test_landscape_is_one_vmap_that_equals_single_runs(problem, landscape):
  losses, series, how = landscape
  assert "jax.vmap over 7 candidates" in how and series.shape == (7, len(problem.times))
  losses, series = losses[:len(LANDSCAPE)], series[:len(LANDSCAPE)]
  for row, loss, values in zip(LANDSCAPE, losses, series):
    theta = jnp.asarray([calibrate.to_unconstrained(n, v) for n, v in zip(problem.params, row)])
    single_loss, _, single = problem.value_and_grad(theta)
    assert loss == pytest.approx(single_loss, rel=1e-6, abs=1e-12)
    np.testing.assert_allclose(values, single, rtol=0, atol=1e-6 * problem.scale)
  assert losses[1] < losses[0] and losses[1] < losses[2]      # the truth is the lowest


def test_landscape_shards_over_devices(landscape, twin_data, tmp_path):
  """Two CPU devices (XLA_FLAGS): the candidates are split over them, same numbers."""
  data = tmp_path / "twin.json"
  data.write_text(json.dumps([np.asarray(a).tolist() for a in twin_data]))   # exact floats
  script = tmp_path / "sharded.py"
  script.write_text(
      "import json, sys\n"
      "sys.path.insert(0, %r)\n"
      "import jax, numpy as np\n"
      "import test_calibrate as tc\n"
      "from sph2p_jax import calibrate\n"
      "t, truth = json.load(open(%r))\n"
      "pb = calibrate.Problem(tc._cfg(), 'P', t, truth, None, ('gas_alpha', 'delta'))\n"
      "losses, _, how = pb.landscape(tc.LANDSCAPE)\n"
      "print(json.dumps({'devices': len(jax.devices()), 'how': how, 'losses': losses.tolist()}))\n"
      % (str(Path(__file__).parent), str(data)))
  root = str(Path(__file__).parents[1])
  env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2",
         "JAX_PLATFORMS": "cpu",
         "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
  out = subprocess.run([sys.executable, str(script)], env=env, capture_output=True,
                       text=True, timeout=600)
  assert out.returncode == 0, out.stderr[-2000:]
  got = json.loads(out.stdout.strip().splitlines()[-1])
  assert got["devices"] == 2 and "on 2 device(s)" in got["how"]
  np.testing.assert_allclose(got["losses"], landscape[0][:len(LANDSCAPE)], rtol=1e-6, atol=1e-12)


def test_repeated_evaluation_is_served_from_the_recent_results(problem, monkeypatch):
  theta = jnp.asarray([calibrate.to_unconstrained("gas_alpha", 0.25),
                       calibrate.to_unconstrained("delta", 0.09)])
  first = problem.value_and_grad(theta)
  monkeypatch.setattr(problem, "_evaluate", lambda th: pytest.fail("evaluated again"))
  again = problem.value_and_grad(np.asarray(theta).tolist())     # same values, other type
  assert again[0] == first[0]


class _StandIn:
  """A stand-in problem: an analytic loss f(gas_alpha) -> (loss, d loss/d gas_alpha),
  unstable above ``unstable_above``; ``landscape`` evaluates the candidates one by one
  with ``landscape_offset`` added to their losses (a vmapped run differs from the single
  ones by its summation order)."""

  params = ("gas_alpha",)

  class sc:  # noqa: N801 - mimics Problem.sc
    class physics:  # noqa: N801
      delta = jnp.zeros((), jnp.float64)

  def __init__(self, f, unstable_above=None, landscape_offset=0.0):
    self.f, self.unstable_above, self.offset = f, unstable_above, landscape_offset
    self.evaluated = []

  def value_and_grad(self, theta):
    from sph2p_jax.numerics import health
    a = float(calibrate.to_physical("gas_alpha", jnp.asarray(theta)[0]))
    self.evaluated.append(a)
    if self.unstable_above is not None and a > self.unstable_above:
      raise health.SimulationUnstable({"time": 0.01, "step": 3, "cause": "density",
                                       "particles": [], "cause_bits": 2})
    loss, slope = self.f(a)
    return loss, np.array([slope * float(jax.nn.sigmoid(jnp.asarray(theta)[0]))]), np.zeros(1)

  def landscape(self, candidates):
    losses = []
    for (a,) in np.atleast_2d(candidates):
      try:
        losses.append(self.value_and_grad(_theta(gas_alpha=a))[0] + self.offset)
      except Exception:
        losses.append(np.inf)
    return np.array(losses), None, "one by one"


def _Quadratic():
  """loss (gas_alpha - 0.7)^2, unstable above gas_alpha = 0.8."""
  return _StandIn(lambda a: ((a - 0.7) ** 2, 2 * (a - 0.7)), unstable_above=0.8)


def test_an_unstable_iterate_is_logged_and_stepped_back_from():
  lines = []
  best, history = calibrate.fit(_Quadratic(), {"gas_alpha": 0.3}, iters=25, lr=1.5,
                                log=lines.append)
  bad = [r for r in history if not np.isfinite(r["loss"])]
  assert bad and all(r["gas_alpha"] > 0.8 for r in bad)
  assert any("unstable" in line for line in lines)
  assert best["gas_alpha"] == pytest.approx(0.7, abs=0.05)


def _cli_files(twin_data, tmp_path):
  """The tiny scene (gas_alpha 0.45) and the twin data as the command reads them."""
  t, p = twin_data
  scene = tmp_path / "tiny.toml"
  scene.write_text(config.to_toml(_cfg(gas_alpha=0.45)))
  data = tmp_path / "probes.csv"
  data.write_text("t,P\n" + "".join(f"{a},{b}\n" for a, b in zip(t, p)))
  return scene, data


def test_cli_fits_writes_its_files_and_refuses_bad_arguments(twin_data, tmp_path, capsys):
  from sph2p_jax.io import config as config_mod
  scene, data = _cli_files(twin_data, tmp_path)
  out = tmp_path / "fit"
  args = [str(scene), "--data", str(data), "--params", "gas_alpha", "--iters", "3",
          "--lr", "0.3", "--landscape", "0.1,0.25,0.6", "--out", str(out)]
  assert cli.calibrate_main(args) == 0
  captured = capsys.readouterr()
  printed = captured.out
  assert "landscape (jax.vmap over 3 candidates" in printed and "best" in printed
  fitted = config_mod.read_toml(out / "calibrated.toml")
  history = list(csv.DictReader(open(out / "history.csv")))
  summary = json.loads((out / "summary.json").read_text())
  # every forward run healthy: an unstable one is scored inf, and the assertions below
  # (a best no worse than the others, the landscape's 0.25) would hold all the same
  assert "unstable" not in printed + captured.err
  assert all(math.isfinite(float(r["loss"])) for r in history), history
  # the start 0.45 is worse than the landscape's 0.25 (the truth is 0.3): the gradient
  # stage starts there, and what is reported is no worse than the landscape's minimum
  assert summary["fit_start_from"] == "landscape" and summary["fit_start"] == {"gas_alpha": 0.25}
  assert len(history) == 4 and float(history[0]["gas_alpha"]) == pytest.approx(0.25, rel=1e-9)
  assert summary["landscape"]["best"] == {"gas_alpha": 0.25}
  assert summary["best_loss"] <= summary["landscape"]["best_loss"] < summary["start_loss"]
  assert summary["best_loss"] <= min(float(r["loss"]) for r in history)
  assert fitted["physics"]["gas_alpha"] == summary["best"]["gas_alpha"]
  assert abs(fitted["physics"]["gas_alpha"] - 0.3) < abs(0.45 - 0.3)
  assert "landscape best {'gas_alpha': 0.25}" in (out / "calibrated.toml").read_text()
  assert "landscape best {'gas_alpha': 0.25}" in printed and "gradient fit (from the landscape" in printed
  assert set(summary["reliability"]) >= {"gradient", "noisy", "settled", "flat", "warnings"}
  assert summary["reliability"]["flat"] is False                 # the truth stands out
  assert all(f"warning: {w}" in printed for w in summary["reliability"]["warnings"])
  laid = config_mod.load_scene(scene, fragments=[out / "calibrated.toml"])
  assert laid["physics"]["gas_alpha"] == fitted["physics"]["gas_alpha"]
  rows = list(csv.DictReader(open(out / "landscape.csv")))
  assert [float(r["gas_alpha"]) for r in rows] == [0.1, 0.25, 0.6]
  assert all(math.isfinite(float(r["loss"])) for r in rows), rows
  assert min(rows, key=lambda r: float(r["loss"]))["gas_alpha"] == "0.25"
  assert min(float(r["loss"]) for r in rows) == summary["landscape"]["best_loss"]
  assert (out / "calibration.png").stat().st_size > 0 and (out / "landscape.png").exists()
  for bad, message in ((["--landscape", "x"], "--landscape"),
                       (["--landscape", "0.2", "--params", "delta"], "scans gas_alpha"),
                       (["--params", "visc"], "--params"), (["--window", "1,0"], "--window"),
                       (["--zoom-width", "gas_alpha=0.1"], "add --refine zoom"),
                       (["--landscape", "0.2", "--refine", "zoom", "--zoom-width", "delta=0.1"],
                        "--zoom-width"),
                       (["--landscape", "0.2", "--refine", "zoom", "--zoom-width",
                         "gas_alpha=-1"], "W > 0")):
    assert cli.calibrate_main([str(scene), "--data", str(data), "--out", str(tmp_path / "x")]
                          + bad) == 2
    assert message in capsys.readouterr().err


def test_new_data_reuse_the_compiled_gradient(twin):
  """set_reference: the data are arguments of the compiled gradient, not constants."""
  compiled, data = twin._value_and_grad, (twin.t_ref, twin.p_ref)
  try:
    twin.set_reference(TIMES, np.zeros(len(TIMES)))
    loss, _, values = twin.value_and_grad(_theta(gas_alpha=0.4))
    assert loss == pytest.approx(np.mean((values / twin.scale) ** 2), rel=1e-12)
    twin.set_reference(*data)
    assert twin.value_and_grad(_theta(gas_alpha=0.4))[0] != loss
    assert twin._value_and_grad is compiled and compiled._cache_size() == 1
  finally:
    twin.set_reference(*data)


def test_the_gradient_stage_starts_from_a_better_landscape_point():
  """The issue's case: a start on the wrong side of a bump and a gradient that leads away.

  The gradient is wrong (always -1: the fit walks to larger gas_alpha from anywhere),
  the landscape has found the minimum: the fit starts there and the reported best is the
  landscape's point, not the fit's walk; with a better start than the landscape's, the
  fit starts from the start."""
  pb = _StandIn(lambda a: ((a - 0.6) ** 2, -1.0), landscape_offset=-1e-9)
  cand = np.array([[0.2], [0.6], [1.0]])
  losses = pb.landscape(cand)[0]
  res = calibrate.staged_fit(pb, {"gas_alpha": 0.05}, iters=4, lr=0.1,
                             landscape=(cand, losses), log=lambda s: None)
  assert pb.evaluated[len(cand)] == pytest.approx(0.05)          # the start, evaluated
  assert res.fit_start_from == "landscape" and res.fit_start == {"gas_alpha": 0.6}
  assert res.history[0]["gas_alpha"] == pytest.approx(0.6, rel=1e-9)
  assert [r["gas_alpha"] for r in res.history] == sorted(r["gas_alpha"] for r in res.history)
  assert res.best == {"gas_alpha": 0.6} and res.best_from == "landscape"
  assert res.best_loss <= losses.min() and res.best_loss <= res.fit_best_loss
  assert res.landscape["best"] == {"gas_alpha": 0.6} and res.landscape["best_loss"] == losses.min()

  good = calibrate.staged_fit(pb, {"gas_alpha": 0.58}, iters=2, lr=0.01,
                              landscape=(np.array([[0.2], [1.0]]), pb.landscape([[0.2], [1.0]])[0]),
                              log=lambda s: None)
  assert good.fit_start_from == "start" and good.history[0]["gas_alpha"] == pytest.approx(0.58)
  assert good.best_from == "gradient fit" and good.best_loss <= min(good.landscape["losses"])


def test_an_unstable_start_falls_back_on_the_landscape():
  pb = _Quadratic()
  cand = np.array([[0.3], [0.6], [0.9]])
  res = calibrate.staged_fit(pb, {"gas_alpha": 0.95}, iters=3, lr=0.1,
                             landscape=(cand, pb.landscape(cand)[0]), log=lambda s: None)
  assert res.start_loss == np.inf and res.fit_start == {"gas_alpha": 0.6}
  assert res.best_loss <= (0.6 - 0.7) ** 2
  with pytest.raises(Exception, match="density"):
    calibrate.staged_fit(pb, {"gas_alpha": 0.95}, iters=3, log=lambda s: None)


def _rough():
  """(gas_alpha - 0.7)^2 with a ripple: the gradient is exact, and rough (issue 16)."""
  return _StandIn(lambda a: ((a - 0.7) ** 2 + 1e-2 * np.sin(300 * a),
                             2 * (a - 0.7) + 3.0 * np.cos(300 * a)))


# Iterations 4-8 of the Buchner P1 fit at dp 0.06 (docs/calibration.md; from
# benchmarks/results/calibration-cpu2-2026-12-14/buchner/history.csv): loss, gas_alpha,
# delta, d loss/d theta of each
BUCHNER = [
    (0.2026931494474411, 0.23900318145751953, 0.0428989939391613, -5.761085033416748, -2.947309732437134),
    (0.19993233680725098, 0.21207183599472046, 0.037767086178064346, 0.449918270111084, 0.04626065865159035),
    (0.19315463304519653, 0.19108012318611145, 0.033821918070316315, -8.498407363891602, -12.038649559020996),
    (0.1954435408115387, 0.17431065440177917, 0.030704889446496964, -34.70334243774414, -102.31978607177734),
    (0.1904299408197403, 0.16065973043441772, 0.028192773461341858, 153.0929718017578, 90.98112487792969)]


def test_reliability_tells_a_noisy_gradient_from_a_smooth_one(tmp_path):
  smooth = calibrate.staged_fit(_StandIn(lambda a: ((a - 0.7) ** 2, 2 * (a - 0.7))),
                                {"gas_alpha": 0.3}, iters=12, lr=0.3, log=lambda s: None)
  g, c = smooth.reliability["gradient"]["gas_alpha"], smooth.reliability["consistency"]
  # Adam crosses the minimum: the raw gradients change sign and scatter more than their
  # mean, but they predict the loss changes between the iterates: no noise
  assert len(g["last"]) == calibrate.NOISE_WINDOW
  assert g["sign_changes"] >= 1 and g["std"] > abs(g["mean"])
  assert c["ratio"] < 0.1 and smooth.reliability["noisy"] is False
  assert smooth.reliability["flat"] is False
  assert not any("noise" in w or "flat" in w for w in smooth.reliability["warnings"])

  rough = calibrate.staged_fit(_rough(), {"gas_alpha": 0.3}, iters=12, lr=0.1,
                               log=lambda s: None)
  c = rough.reliability["consistency"]
  assert c["ratio"] > calibrate.NOISE_RATIO and rough.reliability["noisy"] is True
  assert rough.reliability["flat"] is False
  noisy = [w for w in rough.reliability["warnings"] if "gradient noise exceeds its mean" in w]
  assert len(noisy) == 1

  out = []
  cli.write_calibration_report(rough, str(tmp_path), "stand-in", log=out.append)
  summary = json.loads((tmp_path / "summary.json").read_text())
  assert summary["data"] == "stand-in" and summary["reliability"]["noisy"] is True
  assert summary["reliability"]["warnings"] == rough.reliability["warnings"]
  assert summary["reliability"]["consistency"]["ratio"] == pytest.approx(c["ratio"])
  assert summary["reliability"]["gradient"]["gas_alpha"]["last"] == pytest.approx(
      rough.reliability["gradient"]["gas_alpha"]["last"])
  assert f"warning: {noisy[0]}" in out
  assert f"# warning: {noisy[0]}" in (tmp_path / "calibrated.toml").read_text()

  # the issue's own case: the Buchner fit's last five gradients mispredict its loss
  # changes (RMS 0.0046) a thousandfold
  history = [{"iter": i, "loss": l, "gas_alpha": a, "delta": d, "grad_gas_alpha": ga,
              "grad_delta": gd} for i, (l, a, d, ga, gd) in enumerate(BUCHNER, start=4)]
  rel = calibrate.reliability(history, ("gas_alpha", "delta"))
  assert rel["noisy"] is True and rel["consistency"]["ratio"] > 100
  assert rel["gradient"]["delta"]["sign_changes"] == 3 and rel["settled"] is False


def test_settling_is_judged_against_the_scale_floor_near_a_bound():
  """Iterates near the bound 0 spread over max(|mean|, SCALE_FLOOR): the Buchner zoom's
  last gas_alpha levels (0, 0, 0.0094) spread 9.4 %, not 300 %, and stay unsettled; a
  spread of 0.004 there is settled; away from the floor the mean counts."""
  def rel(values):
    history = [{"iter": i, "loss": 0.1 + 0.01 * i, "gas_alpha": v,
                "grad_gas_alpha": math.nan} for i, v in enumerate(values)]
    return calibrate.reliability(history, ("gas_alpha",), tol=0.0)
  near = rel([0.0, 0.0, 0.0094])
  assert near["iterates"]["gas_alpha"]["spread"] == pytest.approx(0.094)
  assert near["settled"] is False
  assert any("spread over 9.4% of their mean (at least 0.1" in w for w in near["warnings"])
  assert rel([0.0, 0.002, 0.004])["settled"] is True
  far = rel([0.5, 0.52, 0.54])                       # 0.04 / 0.52 = 7.7 %
  assert far["iterates"]["gas_alpha"]["spread"] == pytest.approx(0.04 / 0.52)
  assert far["settled"] is False


def test_reliability_warns_of_a_flat_loss():
  """Flat: the loss range over the evaluated points <= 5 % of the largest loss (or 1e-4)."""
  flat = _StandIn(lambda a: (0.2 + 1e-3 * (a - 0.7) ** 2, 2e-3 * (a - 0.7)))
  cand = np.array([[0.0], [0.5], [1.0]])
  res = calibrate.staged_fit(flat, {"gas_alpha": 0.3}, iters=4, lr=0.1,
                             landscape=(cand, flat.landscape(cand)[0]), log=lambda s: None)
  rng = res.reliability["loss_range"]
  assert res.fit_start == {"gas_alpha": 0.5}          # 0.2 + 4e-5 beats 0.3's 0.2 + 1.6e-4
  assert rng["points"] == 5 + 3 + 1 and rng["span"]["gas_alpha"] == [0.0, 1.0]   # + start
  assert rng["relative"] < calibrate.FLAT_RTOL and res.reliability["flat"] is True
  assert any(w.startswith("loss flat in the window") for w in res.reliability["warnings"])
  # a twin without impact: every point fits the data within 1e-4 (1 % of rho g H RMS)
  tiny = _StandIn(lambda a: (5e-5 * (a - 0.7) ** 2, 1e-4 * (a - 0.7)))
  res = calibrate.staged_fit(tiny, {"gas_alpha": 0.3}, iters=4, lr=0.1, log=lambda s: None)
  assert res.reliability["loss_range"]["relative"] > 0.5 and res.reliability["flat"] is True
  # the same loss scaled up is not flat; points 1e-3 apart are not judged
  steep = _StandIn(lambda a: ((a - 0.7) ** 2, 2 * (a - 0.7)))
  res = calibrate.staged_fit(steep, {"gas_alpha": 0.3}, iters=4, lr=0.1, log=lambda s: None)
  assert res.reliability["flat"] is False
  res = calibrate.staged_fit(flat, {"gas_alpha": 0.3}, iters=3, lr=1e-4, log=lambda s: None)
  assert res.reliability["loss_range"]["judged"] is False and res.reliability["flat"] is None


def test_zoom_refines_a_rough_loss_from_the_losses_alone():
  """A loss whose gradient is its ripple (slope 0.5 cos(5000 a), the trend's 2 (a - 0.5)
  is 0.1 at the start): the zoom's successive landscapes find the trend's minimum from the
  losses alone. 5 candidates a level, each level's span the previous one's spacing."""
  rough = _StandIn(lambda a: ((a - 0.5) ** 2 + 1e-4 * (1 + np.sin(5000 * a)),
                              2 * (a - 0.5) + 0.5 * np.cos(5000 * a)))
  start_loss = rough.f(0.45)[0]
  best, loss, rows = calibrate.zoom(rough, {"gas_alpha": 0.45}, {"gas_alpha": 0.15},
                                    center_loss=start_loss, log=lambda s: None)
  assert best["gas_alpha"] == pytest.approx(0.5, abs=0.025) and loss < start_loss
  assert [r["width_gas_alpha"] for r in rows] == pytest.approx([0.15, 0.075, 0.0375, 0.01875])
  # 4 new points, then the 2 midpoints a level: nothing evaluated twice, not the centre
  assert [r["evaluated"] for r in rows] == [4, 2, 2, 2]
  assert len(rough.evaluated) == 10 and 0.45 not in rough.evaluated
  assert rows[0]["gas_alpha"] == pytest.approx(0.525) and rows[-1]["loss"] == loss
  # points a coarse landscape scored are not redone, and its best counts from the start
  rough.evaluated.clear()
  best, loss, rows = calibrate.zoom(rough, {"gas_alpha": 0.45}, {"gas_alpha": 0.15},
                                    center_loss=start_loss, log=lambda s: None, levels=1,
                                    known=[([0.3], 1.0), ([0.6], rough.f(0.6)[0])])
  assert sorted(rough.evaluated) == pytest.approx([0.375, 0.525])
  assert rows[0]["evaluated"] == 2 and best["gas_alpha"] == pytest.approx(0.525)


def test_zoom_keeps_to_the_bounds_and_steps_over_unstable_candidates():
  quad = _Quadratic()                                  # minimum 0.7, unstable above 0.8
  best, loss, rows = calibrate.zoom(quad, {"gas_alpha": 0.7}, {"gas_alpha": 0.2}, levels=1,
                                    log=lambda s: None)
  assert best == {"gas_alpha": pytest.approx(0.7)} and loss == pytest.approx(0.0)
  assert sorted(quad.evaluated) == pytest.approx([0.5, 0.6, 0.7, 0.8, 0.9])   # 0.9: inf
  quad = _Quadratic()
  calibrate.zoom(quad, {"gas_alpha": 0.05}, {"gas_alpha": 0.15}, levels=1, log=lambda s: None)
  assert min(quad.evaluated) >= 0.0 and len(quad.evaluated) == 4      # 0 once: clipped
  with pytest.raises(ValueError, match="odd"):
    calibrate.zoom(quad, {"gas_alpha": 0.5}, {"gas_alpha": 0.1}, candidates=4)
  with pytest.raises(ValueError, match="exactly the parameters"):
    calibrate.zoom(quad, {"delta": 0.5}, {"delta": 0.1})


def test_staged_fit_with_the_zoom_refines_from_the_landscape():
  rough = _StandIn(lambda a: ((a - 0.5) ** 2 + 1e-4 * (1 + np.sin(5000 * a)),
                              2 * (a - 0.5) + 0.5 * np.cos(5000 * a)))
  cand = np.array([[0.0], [0.15], [0.3], [0.45], [0.6], [0.75], [0.9]])
  res = calibrate.staged_fit(rough, {"gas_alpha": 0.25}, landscape=(cand, rough.landscape(cand)[0]),
                             refine="zoom", levels=4, log=lambda s: None)
  assert res.fit_start_from == "landscape" and res.fit_start == {"gas_alpha": 0.45}
  assert res.best_from == "zoom" and res.best["gas_alpha"] == pytest.approx(0.5, abs=0.025)
  assert [r["iter"] for r in res.history] == [0, 1, 2, 3, 4]
  assert res.history[0]["gas_alpha"] == 0.45 and np.isnan(res.history[1]["grad_gas_alpha"])
  assert res.best_loss <= res.landscape["best_loss"]
  assert res.reliability["zoom_width"] == {"gas_alpha": pytest.approx(0.15 / 8)}
  assert res.reliability["noisy"] is None and res.reliability["flat"] is False
  with pytest.raises(ValueError, match="from a landscape over gas_alpha"):
    calibrate.staged_fit(rough, {"gas_alpha": 0.25}, refine="zoom")
  with pytest.raises(ValueError, match="widths are the zoom's"):
    calibrate.staged_fit(rough, {"gas_alpha": 0.25}, widths={"gas_alpha": 0.1})
  with pytest.raises(ValueError, match="refine must be one of"):
    calibrate.staged_fit(rough, {"gas_alpha": 0.25}, refine="bisect")


def test_landscape_redoes_a_member_short_of_steps_forward_only(twin):
  """A member that ran short of steps is run again on its own with 1.5x the steps an
  instant, forward only (no gradient is compiled for it), and scores as without the redo;
  a second landscape of as many candidates reuses the compiled program."""
  cand = [[0.45]]
  want, want_series, _ = twin.landscape(cand)
  short = twin.with_params(("gas_alpha",))
  short.steps_per_interval = twin.steps_per_interval // 2
  seen = []
  short.progress = seen.append
  losses, series, _ = short.landscape(cand)
  # the batch's time at each instant, reaching the last one in the redo
  assert len(seen) >= len(twin.times) and float(max(seen)) == pytest.approx(twin.times[-1])
  assert short.steps_per_interval > twin.steps_per_interval // 2
  assert short._value_and_grad is None                     # no gradient was compiled
  np.testing.assert_allclose(losses, want, rtol=1e-3, atol=1e-7)
  np.testing.assert_allclose(series, want_series, rtol=1e-3, atol=1e-3 * np.abs(want_series).max())
  # a zoom's levels call the landscape again with as many candidates: one compile
  compiled = twin._batched
  assert np.isfinite(twin.landscape([[0.35]])[0]).all()
  assert twin._batched is compiled and compiled._cache_size() == 1
  assert short._batched is not compiled                     # its own steps: its own program


def test_a_rollout_short_at_any_instant_is_redone_not_only_at_the_last(twin):
  """K steps an instant bound each interval: a run short of one instant reads its value
  there early and may still reach the later instants with the steps it has to spare in
  them. Such a run is redone with more steps, whatever its last instant reads (measured
  before 2026-12-25, thirty-seventh session, when only the last instant was checked: the
  landscape's member at 0.45 with 58 steps an instant scored 2.71e-4 against 2.44e-4)."""
  pb = twin.with_params(("gas_alpha",))
  theta = _theta(gas_alpha=0.45)
  times = np.asarray(pb.times)
  k = pb.steps_per_interval
  assert pb._checked(False, 0, times.copy(), theta) is None
  early = times.copy()
  early[2] -= 0.3 * (times[2] - times[1])               # short at the third instant only
  why = pb._checked(False, 0, early, theta)
  assert why is not None and f"short of {times[2]:.6g} s" in why
  assert pb.steps_per_interval == int(k * 1.5) + 1 and pb._batched is None
  with pytest.raises(calibrate.health.SimulationUnstable):
    pb._checked(False, 1, early, theta)                  # a failed run is not redone
  assert list(pb._short(np.stack([times, early])).any(axis=-1)) == [False, True]
  assert list(np.nonzero(pb._short(early))[0]) == [2]


def test_reproducibility_says_when_the_zooms_gain_is_round_off():
  """The best point run on its own scores another loss than in its batch (float32, another
  summation order): a zoom gain within that spread gets a warning naming the landscape's
  best point; a gain beyond it none; a best point failing on its own a warning too."""
  bowl = _StandIn(lambda a: ((a - 0.5) ** 2 + 0.1, 2 * (a - 0.5)))
  cand = np.array([[0.0], [0.3], [0.6], [0.9]])
  fit = lambda: calibrate.staged_fit(bowl, {"gas_alpha": 0.25}, landscape=(
      cand, bowl.landscape(cand)[0]), refine="zoom", levels=3, log=lambda s: None)
  res = fit()
  gain = res.landscape["best_loss"] - res.best_loss          # 0.01 - (best - 0.5)^2
  assert res.best_from == "zoom" and res.landscape["best"] == {"gas_alpha": 0.6}
  assert 0.009 < gain < 0.0101
  entry = calibrate.note_reproducibility(res, res.best_loss + 2 * gain)
  assert entry == {"loss_in_batch": res.best_loss, "loss_alone": res.best_loss + 2 * gain,
                   "spread": pytest.approx(2 * gain), "zoom_gain": pytest.approx(gain)}
  (line,) = [w for w in res.reliability["warnings"] if "round-off" in w]
  assert "landscape's best point {'gas_alpha': 0.6}" in line and "not a fit" in line
  res = fit()
  calibrate.note_reproducibility(res, res.best_loss - 0.1 * gain)
  assert res.reliability["reproducibility"]["spread"] == pytest.approx(0.1 * gain)
  assert not [w for w in res.reliability["warnings"] if "round-off" in w or "own" in w]
  res = fit()
  calibrate.note_reproducibility(res, math.inf)
  assert any("failed when run on its own" in w for w in res.reliability["warnings"])
  # a zoom that kept the landscape's point (gain 0) has moved by nothing: no warning
  res = fit()
  res = dataclasses.replace(res, best=res.landscape["best"], best_loss=res.landscape["best_loss"],
                            reliability={"warnings": []})
  assert calibrate.note_reproducibility(res, res.best_loss + 1e-3)["zoom_gain"] == 0
  assert res.reliability["warnings"] == []


class _StandIn2(_StandIn):
  """A stand-in over (gas_alpha, delta): f(a, d) -> loss; no gradient (the zoom's)."""

  params = ("gas_alpha", "delta")

  def value_and_grad(self, theta):
    a, d = (float(calibrate.to_physical(n, t)) for n, t in zip(self.params, theta))
    self.evaluated.append((a, d))
    return self.f(a, d), np.zeros(2), np.zeros(1)

  def landscape(self, candidates):
    out = [self.value_and_grad(_theta(gas_alpha=a, delta=d))[0] for a, d in candidates]
    return np.array(out), None, "one by one"


def _coupled(a, d):
  """A tilted, rippled bowl with its minimum near (0.5, 0.1): the two parameters trade
  against each other (the cross term), the ripple's slope is 60x the trend's near it."""
  return ((a - 0.5) ** 2 + 4.0 * (d - 0.1) ** 2 + 0.8 * (a - 0.5) * (d - 0.1)
          + 1e-4 * (1 + np.sin(5000 * a)))


@pytest.mark.parametrize("delta0", [0.05, 0.2])
def test_two_parameter_zoom_sweeps_one_axis_after_the_other(delta0):
  """gas_alpha and delta from a start off by 2x in delta: the landscape over gas_alpha
  (at the start's delta), then the zoom one parameter after the other (4 + 4 points a
  level, widths halved), delta's first half-width its start value: both within the
  issue's bounds (gas_alpha 5 %, delta 10 %) after 4 levels, in 8 runs a level."""
  bowl = _StandIn2(_coupled)
  cand = np.array([[a, delta0] for a in (0.0, 0.15, 0.3, 0.45, 0.6, 0.75, 0.9)])
  res = calibrate.staged_fit(bowl, {"gas_alpha": 0.25, "delta": delta0}, refine="zoom",
                             landscape=(cand, bowl.landscape(cand)[0]), levels=4,
                             log=lambda s: None)
  assert res.fit_start == {"gas_alpha": 0.45, "delta": delta0} and res.best_from == "zoom"
  assert res.best["gas_alpha"] == pytest.approx(0.5, rel=0.05)
  assert res.best["delta"] == pytest.approx(0.1, rel=0.10)
  assert res.reliability["zoom_width"] == {"gas_alpha": pytest.approx(0.15 / 8),
                                           "delta": pytest.approx(delta0 / 8)}
  assert [r["iter"] for r in res.history] == [0, 1, 2, 3, 4]
  assert all(np.isnan(r["grad_delta"]) for r in res.history)
  # the zoom's last three levels are judged as iterates: within 5 % of each other
  assert res.reliability["settled"] is True and not res.reliability["warnings"]
  assert res.reliability["iterates"]["delta"]["spread"] <= calibrate.SETTLED_SPREAD
  zoom_runs = len(bowl.evaluated) - len(cand) - 1          # less the landscape, the start
  assert zoom_runs <= 4 * 8
  # the product grid covers the same levels with 24 new points the first level
  grid = _StandIn2(_coupled)
  _, _, rows = calibrate.zoom(grid, res.fit_start, {"gas_alpha": 0.15, "delta": delta0},
                              levels=1, center_loss=_coupled(0.45, delta0),
                              log=lambda s: None)
  assert rows[0]["evaluated"] == 24
  with pytest.raises(ValueError, match="sweep must be"):
    calibrate.zoom(grid, res.fit_start, {"gas_alpha": 0.1, "delta": 0.1}, sweep="spiral")
  with pytest.raises(ValueError, match="not among the fitted"):
    calibrate.staged_fit(bowl, {"gas_alpha": 0.25, "delta": delta0}, refine="zoom",
                         landscape=(cand, bowl.landscape(cand)[0]), widths={"eta": 0.1})


def test_cli_says_what_to_change_when_the_start_is_unstable(tmp_path, capsys):
  """A start the scene cannot run (delta 0.3 with Verlet every 40 steps: docs/stability.md;
  the kick-drift, the default, runs it) stops before anything is written, with exit 3 and
  the limit it passed, not a traceback."""
  raw = tiny_dam_break(0.03, scene={"dp": 0.02}, physics={"delta": 0.3, "gas_alpha": 0.3},
                       time={"scheme": "verlet"})
  scene = tmp_path / "high_delta.toml"
  scene.write_text(config.to_toml(config.validate(raw)))
  data = tmp_path / "p.csv"
  data.write_text("t,P\n0.01,10\n0.02,20\n0.03,15\n")
  out = tmp_path / "fit"
  rc = cli.calibrate_main([str(scene), "--data", str(data), "--params", "gas_alpha,delta",
                           "--landscape", "0.1,0.3", "--refine", "zoom", "--out", str(out),
                           "--set", "time.t_end=0.03"])
  err = capsys.readouterr().err
  assert rc == 3 and "Traceback" not in err and not out.exists()
  assert err.startswith("unstable: the scene as given, the fit's start, fails") and "density" in err
  assert "physics.delta = 0.3 is above 0.1" in err and "time.verlet_steps = 10" in err
  assert err.rstrip().endswith(f"run {scene} --set time.t_end=0.03` completes")


def test_cli_zoom_refines_the_landscape_and_writes_the_same_report(twin_data, tmp_path, capsys,
                                                                   monkeypatch):
  from sph2p_jax.io import config as config_mod
  scene, data = _cli_files(twin_data, tmp_path)
  out = tmp_path / "zoom"
  assert cli.calibrate_main([str(scene), "--data", str(data), "--params", "gas_alpha",
                             "--landscape", "0.1,0.25,0.6", "--refine", "zoom",
                             "--levels", "2", "--out", str(out)]) == 0
  printed = capsys.readouterr().out
  summary = json.loads((out / "summary.json").read_text())
  history = list(csv.DictReader(open(out / "history.csv")))
  assert summary["refine"] == "zoom" and summary["fit_start"] == {"gas_alpha": 0.25}
  assert [int(r["iter"]) for r in history] == [0, 1, 2]
  assert summary["best_loss"] <= summary["landscape"]["best_loss"]
  # the zoom's first level spans 0.25 +- 0.15 (the landscape's spacing next to 0.25)
  assert summary["reliability"]["zoom_width"]["gas_alpha"] == pytest.approx(0.075)
  assert abs(summary["best"]["gas_alpha"] - 0.3) <= 0.0375 + 1e-9
  assert "zoom level 2" in printed and "zoom (from the landscape" in printed
  # the best point run on its own (the "after" curve) reproduces its loss in the batch
  rep = summary["reliability"]["reproducibility"]
  assert rep["loss_in_batch"] == summary["best_loss"] and rep["spread"] < rep["zoom_gain"]
  assert "run on its own (spread" in printed and "round-off" not in printed
  fitted = config_mod.read_toml(out / "calibrated.toml")
  assert fitted["physics"]["gas_alpha"] == summary["best"]["gas_alpha"]
  assert (out / "calibration.png").stat().st_size > 0
  for bad, message in ((["--refine", "zoom"], "--refine"),
                       (["--refine", "zoom", "--landscape", "0.2", "--levels", "0"], "--levels")):
    assert cli.calibrate_main([str(scene), "--data", str(data), "--out", str(tmp_path / "x")]
                              + bad) == 2
    assert message in capsys.readouterr().err
  # every forward run is on file: the landscape's 3, the start, the zoom's new points
  rows = list(csv.DictReader(open(out / "evaluations.csv")))
  ran = 4 + sum(int(r["evaluated"]) for r in history[1:] if r.get("evaluated"))
  assert len(rows) == ran, (len(rows), ran)
  at = {float(r["gas_alpha"]): float(r["loss"]) for r in rows}
  assert at[summary["best"]["gas_alpha"]] == summary["best_loss"]
  # the same command with one level more runs only the new level's points
  argv = [str(scene), "--data", str(data), "--params", "gas_alpha", "--landscape",
          "0.1,0.25,0.6", "--refine", "zoom", "--levels", "3", "--out", str(out)]
  assert cli.calibrate_main(argv) == 0
  printed = capsys.readouterr().out
  assert f"{len(rows)} forward runs on file" in printed
  again = json.loads((out / "summary.json").read_text())
  new_rows = list(csv.DictReader(open(out / "evaluations.csv")))
  level3 = list(csv.DictReader(open(out / "history.csv")))[3]
  assert len(new_rows) == len(rows) + int(level3["evaluated"]) and int(level3["evaluated"]) > 0
  assert again["best_loss"] <= summary["best_loss"]
  # another calibration into the same DIR is refused, its files kept
  kept = (out / "evaluations.csv").read_text()
  assert cli.calibrate_main(argv[:-2] + ["--window", "0.02,0.06", "--out", str(out)]) == 2
  assert "holds the evaluations of another calibration" in capsys.readouterr().err
  assert (out / "evaluations.csv").read_text() == kept
  # so is the same calibration after an edit of the package (uncommitted: the git
  # commit is the same, the source hash not)
  from sph2p_jax.io import output
  monkeypatch.setattr(output, "source_sha256", lambda root=None: "0" * 64)
  assert cli.calibrate_main(argv) == 2
  assert "holds the evaluations of another calibration" in capsys.readouterr().err
  assert (out / "evaluations.csv").read_text() == kept


def test_the_command_line_prints_the_forward_runs_progress_at_most_every_interval(monkeypatch):
  import time
  clock = iter([0.0, 10.0, 70.0, 90.0, 200.0, 201.0])
  monkeypatch.setattr(time, "monotonic", lambda: next(clock))
  lines = []
  progress = cli._ForwardProgress(1.3, every=60.0, log=lines.append)
  for t in (0.005, 0.1, 0.5, 0.6, 1.2, 0.005):       # the last: a new batch
    progress(t)
  assert lines == ["  forward runs at t = 0.5 of 1.3 s (38%) after 1.2 min",
                   "  forward runs at t = 1.2 of 1.3 s (92%) after 3.3 min"]


def test_evaluation_file_reads_back_whole_rows_and_drops_a_cut_one(tmp_path):
  from sph2p_jax.io import evaluations
  times = [0.01, 0.02]
  f = evaluations.EvaluationFile(str(tmp_path), "key", ("gas_alpha", "delta"), times)
  f.append([[0.1, 0.05], [0.2, 0.05]], [1.5e-3, np.inf], [[1.0, 2.0], [np.nan, np.nan]])
  with open(tmp_path / "evaluations.csv", "a") as out:
    out.write("0.3,0.05,2.2e-3,1.0")                  # a kill in the middle of a row
  back = evaluations.EvaluationFile(str(tmp_path), "key", ("gas_alpha", "delta"), times)
  assert len(back.known) == 2 and back.find([0.3, 0.05]) is None
  loss, series = back.find([0.1, 0.05])
  assert loss == 1.5e-3 and list(series) == [1.0, 2.0]
  assert back.find([0.2, 0.05])[0] == np.inf and np.isnan(back.find([0.2, 0.05])[1]).all()
  assert (tmp_path / "evaluations.csv").read_text().endswith("nan\n")   # the cut row gone
  with pytest.raises(evaluations.EvaluationsError, match="another calibration"):
    evaluations.EvaluationFile(str(tmp_path), "other", ("gas_alpha", "delta"), times)
  with pytest.raises(evaluations.EvaluationsError, match="another calibration"):
    evaluations.EvaluationFile(str(tmp_path), "key", ("gas_alpha",), times)
  with open(tmp_path / "evaluations.csv", "a") as out:
    out.write("0.3,0.05,x,1.0,2.0\n")                 # edited by hand
  with pytest.raises(evaluations.EvaluationsError, match="not numbers"):
    evaluations.EvaluationFile(str(tmp_path), "key", ("gas_alpha", "delta"), times)


def _probe_kinds_cfg(**scene):
  raw = _cfg()
  raw["scene"] = {**raw["scene"], **scene}
  raw["probes"]["level"] = [{"name": "L", "x": 0.3}]
  # the impact wall up to the lid, and (as written, within the config's tolerance of the
  # face x = 0) the left wall's lower half
  raw["probes"]["force"] = [{"name": "F", "start": [0.48, 0.0], "end": [0.48, 0.32]},
                            {"name": "G", "start": [0.0, 0.0], "end": [1e-10, 0.16]}]
  raw["probes"]["velocity"] = [{"name": "U", "point": [0.3, 0.05]}]
  raw["probes"]["maxz"] = [{"name": "Z", "point": [0.3, 0.0]}]
  return config.validate(raw)


def test_each_probe_kind_has_the_loss_scale_of_its_unit():
  """calibrate.probe_scale: a pressure by rho g H, a level or a front by H, a force by the
  hydrostatic force of a head H on its patch as the probe integrates it, on the tank as
  built (the tiny scene's column H = 0.2 m; its 0.48 m x 0.32 m tank built at dp 0.035 to 0.49 m x 0.315 m).
  A level's loss was scaled by rho g H before 2026-12-24: 1e-8 of its own (a fit's tol,
  an absolute loss, met at once)."""
  from sph2p_jax.io import scene as scene_mod
  from sph2p_jax.measure import probes
  spec = calibrate.spec_mod.of(_probe_kinds_cfg(dp=0.035))   # 0.32 m is 9.1 dp
  physics = scene_mod.build(spec).physics
  rho_g_H = 1000.0 * 9.81 * 0.2
  assert calibrate.probe_scale(spec, physics, "P") == (pytest.approx(rho_g_H), "Pa")
  assert calibrate.probe_scale(spec, physics, "L") == (pytest.approx(0.2), "m")
  built = probes.built_tank(np.asarray(spec.scene.tank), spec.scene.dp)
  f, g = spec.probes.force
  start, end = probes.force_patch(spec.scene, f)
  assert start.tolist() == [built[0], 0.0] and end.tolist() == [built[0], built[1]]
  assert built[1] < 0.32                          # the patch is cut to the built lid
  assert calibrate.probe_scale(spec, physics, "F") == (pytest.approx(rho_g_H * built[1]), "N/m")
  # an end written 1e-10 m off the face x = 0 (the config accepts it) lies on that face
  start, end = probes.force_patch(spec.scene, g)
  assert start.tolist() == [0.0, 0.0] and end.tolist() == [0.0, 0.16]
  assert calibrate.probe_scale(spec, physics, "G") == (pytest.approx(rho_g_H * 0.16), "N/m")
  assert {"F", "G"} <= set(probes.from_config(spec, physics))
  # a velocity gauge's components, by sqrt(g H)
  assert calibrate.probe_scale(spec, physics, "U_velx") == (pytest.approx((9.81 * 0.2) ** 0.5),
                                                            "m/s")
  assert calibrate.probe_kind(spec, "U_vely") == "velocity"
  assert calibrate.probe_kind(spec, "U") is None
  # a maxz gauge's height, by H, as a level's
  assert calibrate.probe_scale(spec, physics, "Z") == (pytest.approx(0.2), "m")
  assert calibrate.probe_kind(spec, "Z") == "maxz"
  assert set(calibrate.probe_names(spec)) <= set(probes.from_config(spec, physics))
  # rho and g are the scene's: under a gravity of 4.9 m/s^2 the scale halves
  spec = calibrate.spec_mod.of(_probe_kinds_cfg(dp=0.035, gravity=[0.0, -4.905]))
  physics = scene_mod.build(spec).physics
  assert calibrate.probe_scale(spec, physics, "P")[0] == pytest.approx(rho_g_H / 2)


def test_data_of_another_unit_than_the_probe_are_refused(tmp_path, capsys):
  """Shipped data in Pa do not fit a level (m) or a force probe (N/m): the command says
  which unit each has, before anything runs or is written."""
  scene = tmp_path / "kinds.toml"
  scene.write_text(config.to_toml(_probe_kinds_cfg()))
  out = tmp_path / "x"
  for args, message in (
      (["--probe", "L", "--data", "zhou-P"], "zhou-P is a series in Pa and probe 'L' reads m"),
      (["--probe", "F", "--data", "buchner-P1"], "probe 'F' reads N/m"),
      (["--probe", "P", "--data", "zhou-H1"], "zhou-H1 is a series in m and probe 'P' reads Pa"),
      (["--probe", "U_velx", "--data", "zhou-P"], "probe 'U_velx' reads m/s"),
      (["--probe", "Typo", "--data", "zhou-H1"], "'Typo' is not a probe of the scene (its probes: ['F', 'G', 'L', 'P', 'U_velx', 'U_vely', 'Z'])")):
    assert cli.calibrate_main([str(scene), "--out", str(out)] + args) == 2
    assert message in capsys.readouterr().err
  assert not out.exists()


def _no_forward_run(monkeypatch):
  """Makes building a scene or sizing its steps by a forward run fail the test."""
  monkeypatch.setattr(calibrate.scene_mod, "build", lambda *a, **k: pytest.fail("built"))
  monkeypatch.setattr(calibrate.Problem, "_estimate_steps",
                      lambda self: pytest.fail("forward run"))


def test_the_reference_csv_must_be_finite_but_need_not_increase(tmp_path):
  """calibrate.reference refuses a CSV whose t or probe column holds nan or inf (the loss
  would be NaN, found only after the whole fit), naming the file, the column and the
  first t or line; a t that steps back is read as it is (the loss interpolates the run
  at the data's instants, as digitised series need)."""
  from sph2p_jax.io import data
  nan_p = tmp_path / "nan_p.csv"
  nan_p.write_text("t,P,H1\n0.01,10.0,nan\n0.02,nan,0.1\n0.03,30.0,0.1\n")
  with pytest.raises(data.DataError) as info:
    calibrate.reference(str(nan_p), "P")
  assert str(info.value) == (f"{nan_p}: column 'P' is not finite (nan) at t = 0.02 s "
                             "(line 3): the data to fit must be finite numbers; fix or "
                             "remove that row")
  inf_t = tmp_path / "inf_t.csv"
  inf_t.write_text("t,P\n0.01,10.0\n0.02,20.0\ninf,30.0\n")
  with pytest.raises(data.DataError, match=r"inf_t.csv: column 't' is not finite \(inf\) "
                                           r"at line 4"):
    calibrate.reference(str(inf_t), "P")
  back = tmp_path / "back.csv"
  back.write_text("t,P\n0.01,10.0\n0.03,30.0\n0.02,20.0\n")
  t, p = calibrate.reference(str(back), "P")
  np.testing.assert_array_equal(t, [0.01, 0.03, 0.02])
  np.testing.assert_array_equal(p, [10.0, 30.0, 20.0])


def test_output_every_beyond_t_end_is_refused_before_the_scene_is_built(monkeypatch):
  """The loss compares at the output instants every, 2 every, ... t_end: with
  output.every > time.t_end there is none (0.2 against 0.05 gave an IndexError) or the
  one there is lies past t_end (0.06). Refused before the scene is built or run."""
  _no_forward_run(monkeypatch)
  for every in (0.2, 0.06):
    cfg = config.validate(tiny_dam_break(0.05, every=every))
    with pytest.raises(config.ConfigError) as info:
      calibrate.Problem(cfg, "P", TIMES, np.zeros(len(TIMES)), None)
    assert str(info.value) == (
        f"output.every: {every:g} s is longer than time.t_end = 0.05 s: the calibration "
        "compares the probe with the data at the output instants (every, 2 every, ... "
        "t_end); make output.every at most time.t_end")


def test_set_reference_refuses_data_that_are_not_finite(twin):
  """Data given to a Problem directly are checked too (ValueError, the first point), and
  the problem keeps the data it had."""
  before = twin.p_ref.copy()
  p = np.array(before, float)
  p[2] = np.nan
  with pytest.raises(ValueError) as info:
    twin.set_reference(twin.times, p)
  assert str(info.value) == ("the data are not finite at point 2 (t = 0.03 s, value nan): "
                             "give finite numbers")
  with pytest.raises(ValueError, match=r"at point 0 \(t = inf s"):
    twin.set_reference(np.concatenate([[np.inf], twin.times[1:]]), before)
  np.testing.assert_array_equal(twin.p_ref, before)


def test_cli_refuses_bad_data_and_output_instants_before_running(tmp_path, capsys,
                                                                 monkeypatch):
  """The reviewer's three inputs end in one line `error: ...`, exit 2, before the scene's
  forward sizing run and before anything is written: rows of two values under a header
  of three columns, a NaN in the probe's column, and output.every > time.t_end."""
  _no_forward_run(monkeypatch)
  scene = tmp_path / "tiny.toml"
  scene.write_text(config.to_toml(_cfg(gas_alpha=0.45)))
  short, nan_p, good = tmp_path / "short.csv", tmp_path / "nan.csv", tmp_path / "good.csv"
  short.write_text("t,X,P\n0.01,1.0\n0.02,2.0\n0.03,3.0\n")
  nan_p.write_text("t,P\n0.01,1.0\n0.02,2.0\n0.03,nan\n")
  good.write_text("t,P\n0.01,1.0\n0.02,2.0\n0.03,3.0\n")
  out = tmp_path / "fit"
  for args, message in (
      (["--data", str(short)], f"error: {short}: line 2 has 2 values where the header "
                               "(line 1) has 3 columns ['t', 'X', 'P']"),
      (["--data", str(nan_p)], f"error: {nan_p}: column 'P' is not finite (nan) at t = "
                               "0.03 s (line 4): the data to fit must be finite numbers; "
                               "fix or remove that row"),
      (["--data", str(good), "--set", "output.every=0.2", "--set",
        "output.snapshot_every=0.2"],
       "error: output.every: 0.2 s is longer than time.t_end = 0.06 s: the calibration "
       "compares the probe with the data at the output instants (every, 2 every, ... "
       "t_end); make output.every at most time.t_end")):
    assert cli.calibrate_main([str(scene), "--out", str(out)] + args) == 2
    err = capsys.readouterr().err
    assert err.strip() == message and "Traceback" not in err
  assert not out.exists()


def test_a_level_gauge_is_a_gradient_target():
  """A level's reading interpolates the crossing of phi = 1/2 between its samples
  (probes.wetted_length): its loss has a gradient through the rollout, equal to central
  differences (measured: -2.352e-7 / -2.568e-7 against -2.323e-7 / -2.569e-7 at eps
  1e-3), where the count of wet samples it was before 2026-12-24 gave exactly 0."""
  raw = _cfg()
  raw["probes"]["level"] = [{"name": "L", "x": 0.1}]          # in the collapsing column
  pb = calibrate.Problem(config.validate(raw), "L", TIMES, np.zeros(len(TIMES)), None,
                         ("gas_alpha", "delta"))
  _, _, truth = pb.value_and_grad(_theta(gas_alpha=0.3, delta=0.1))
  assert np.all(np.diff(truth) < 0) and 0.15 < truth[-1] < truth[0] < 0.2   # it falls
  pb.set_reference(pb.times, truth)
  theta = _theta(gas_alpha=0.22, delta=0.08)
  loss, grad, _ = pb.value_and_grad(theta)
  assert loss > 0 and np.all(grad != 0)
  eps = 1e-3
  rows = [[float(calibrate.to_physical(n, theta[j] + s * eps * (i == j)))
           for j, n in enumerate(pb.params)] for i in range(2) for s in (1, -1)]
  fd = pb.landscape(np.array(rows))[0]
  for i in range(2):
    assert grad[i] == pytest.approx((fd[2 * i] - fd[2 * i + 1]) / (2 * eps), rel=0.05)
