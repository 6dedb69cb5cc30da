"""Differentiable calibration: fit gas_alpha (and delta) to a pressure series with optax.

    python -m sph2p_jax.calibrate SCENE.toml --data zhou-P --params gas_alpha[,delta]
        [--probe P] [--window T0,T1] [--iters N] [--lr LR] [--set KEY=VALUE ...] [--out DIR]

How gradients are taken (docs/calibration.md): the loss is a function of the whole
rollout, a lax.scan over the output instants whose body (one output interval, a lax.scan
of K steps) is a ``jax.checkpoint``, and each step is a checkpoint too; reverse mode then
stores one state per instant and one per step of the interval being replayed, so memory
grows with T + K, not with T x K x pairs. Neighbour lists are integer indices: they carry
no gradient, and they are rebuilt inside the differentiated scan exactly as in a forward
run (the same positions give the same lists), so the gradient is that of the forward
model with its lists held piecewise constant, which is the forward model itself. The time
step is ``stop_gradient``ed: the time grid is held fixed with respect to the parameters.
After each evaluation the list's overflow flag is checked; if it overflowed the list is
reallocated larger outside jit and the evaluation redone.

Parameters are optimised in an unconstrained space: gas_alpha = softplus(theta) >= 0,
delta = sigmoid(theta) in (0, 1).
Loss: mean over the data instants inside the window of ((p_sim - p_data) / (rho g H))^2,
p_sim linearly interpolated from the output instants.
"""
from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from sph2p_jax import config as config_mod, data as data_mod, health, neighbours, probes
from sph2p_jax import scene as scene_mod
from sph2p_jax.api import make_search
from sph2p_jax.integrator import run_steps

PARAMS = ("gas_alpha", "delta")


def to_physical(name, theta):
  return jax.nn.softplus(theta) if name == "gas_alpha" else jax.nn.sigmoid(theta)


def to_unconstrained(name, value: float) -> float:
  if name == "gas_alpha":
    value = max(value, 1e-6)
    return float(value + math.log(-math.expm1(-value)))   # softplus^-1
  value = min(max(value, 1e-6), 1 - 1e-6)
  return float(math.log(value / (1 - value)))


class Problem:
  """A scene, a probe and a reference series, with a differentiable loss of the params."""

  def __init__(self, cfg: dict, probe: str, t_ref, p_ref, window, params=("gas_alpha",),
               capacity: float = 1.5):
    self.cfg, self.params = cfg, tuple(params)
    self.sc = scene_mod.build(cfg)
    self.search = make_search(self.sc)
    fns = probes.from_config(cfg, self.sc.physics)
    if probe not in fns:
      raise ValueError(f"probe {probe!r} is not in the scene (probes: {sorted(fns)})")
    self.probe_name = probe
    every = cfg["output"]["every"]
    t_end = cfg["time"]["t_end"]
    self.times = np.arange(1, int(round(t_end / every)) + 1) * every
    lo, hi = window if window is not None else (0.0, t_end)
    t_ref, p_ref = np.asarray(t_ref, float), np.asarray(p_ref, float)
    keep = (t_ref >= max(lo, self.times[0])) & (t_ref <= min(hi, self.times[-1]))
    if keep.sum() < 2:
      raise ValueError(f"fewer than two data points inside the window [{lo}, {hi}] s "
                       f"and the run's span [{self.times[0]:.3g}, {t_end}] s")
    self.t_ref, self.p_ref = t_ref[keep], p_ref[keep]
    self.scale = 1000.0 * 9.81 * max(b["size"][-1] for b in cfg["scene"]["water"])
    self.capacity = capacity
    self.nbrs = self.search.allocate(self.sc.state.position,
                                     extra_capacity=self._extra(capacity))
    self.steps_per_interval = self._estimate_steps()
    self._value_and_grad = None

  def _extra(self, mult):
    n = self.sc.state.n
    return max(int(math.ceil((mult - 1.0) * neighbours.pair_count(
        self.search.allocate(self.sc.state.position)) / n)) + 1, 1)

  def _estimate_steps(self) -> int:
    """Steps per output interval: a forward run's largest count, with 25% to spare."""
    from sph2p_jax import driver
    counts = []
    runner = driver.Runner(self.sc.physics, self.search, self.sc.limits, 16)
    st, nb = self.sc.state, runner.allocate(self.sc.state)
    hl = health.initial(0.0, st.density.dtype)
    for t in self.times:
      s0 = int(st.step)
      st, nb, hl = runner.advance_to(st, nb, hl, float(t))
      if int(hl.cause):
        raise health.SimulationUnstable({"time": float(hl.bad_time), "step": int(hl.bad_step),
                                         "cause": health.describe(int(hl.cause)),
                                         "particles": [], "cause_bits": int(hl.cause)})
      counts.append(int(st.step) - s0)
    return int(math.ceil(1.25 * max(counts))) + 2

  def physics_for(self, theta):
    ph = self.sc.physics
    return ph.replace(**{n: to_physical(n, theta[i]).astype(ph.delta.dtype)
                         for i, n in enumerate(self.params)})

  def series(self, physics):
    """Probe values at the output instants, plus (overflowed, cause, final time)."""
    probe = probes.from_config(self.cfg, physics)[self.probe_name]
    K = self.steps_per_interval
    search, limits = self.search, self.sc.limits

    @jax.checkpoint
    def interval(carry, t_target):
      state, nbrs, hl = carry
      hl = hl.replace(t_target=t_target)
      state, nbrs, hl = run_steps(state, nbrs, hl, physics, search, limits, K,
                                  checkpoint_steps=True)
      return (state, nbrs, hl), probe(state)

    st = self.sc.state
    hl = health.initial(0.0, st.density.dtype)
    (st, nbrs, hl), values = jax.lax.scan(
        interval, (st, self.nbrs, hl), jnp.asarray(self.times, st.density.dtype))
    return values, (nbrs.did_buffer_overflow, hl.cause, st.time)

  def loss_fn(self, theta):
    values, aux = self.series(self.physics_for(theta))
    sim = jnp.interp(jnp.asarray(self.t_ref, values.dtype),
                     jnp.asarray(self.times, values.dtype), values)
    err = (sim - jnp.asarray(self.p_ref, values.dtype)) / self.scale
    return jnp.mean(err**2), (values, aux)

  def value_and_grad(self, theta):
    """(loss, grad, probe series) with overflow and health checked; host-side driver."""
    for _ in range(6):
      if self._value_and_grad is None:
        self._value_and_grad = jax.jit(jax.value_and_grad(self.loss_fn, has_aux=True))
      (loss, (values, aux)), grad = self._value_and_grad(theta)
      overflow, cause, t_final = aux
      if bool(overflow):
        self.capacity *= 1.5
        self.nbrs = self.search.allocate(self.sc.state.position,
                                         extra_capacity=self._extra(self.capacity))
        self._value_and_grad = None
        continue
      if int(cause):
        raise health.SimulationUnstable({"time": float(t_final), "step": -1,
                                         "cause": health.describe(int(cause)),
                                         "particles": [], "cause_bits": int(cause)})
      if float(t_final) < self.times[-1] * (1 - 1e-6):
        self.steps_per_interval = int(self.steps_per_interval * 1.5) + 1
        self._value_and_grad = None
        continue
      return float(loss), np.asarray(grad), np.asarray(values)
    raise RuntimeError("calibration could not size its neighbour list or step count")


def fit(problem: Problem, start: dict, iters: int = 30, lr: float = 0.1, log=print,
        tol: float = 0.0):
  """Adam in the unconstrained space; returns (best params, history rows)."""
  import optax
  theta = jnp.asarray([to_unconstrained(n, start[n]) for n in problem.params],
                      problem.sc.physics.delta.dtype)
  opt = optax.adam(lr)
  state = opt.init(theta)
  history = []
  best = (np.inf, None)
  for it in range(iters + 1):
    t0 = time.perf_counter()
    loss, grad, _ = problem.value_and_grad(theta)
    values = {n: float(to_physical(n, theta[i])) for i, n in enumerate(problem.params)}
    row = {"iter": it, "loss": loss, **values,
           **{f"grad_{n}": float(grad[i]) for i, n in enumerate(problem.params)},
           "wall_s": time.perf_counter() - t0}
    history.append(row)
    log("  ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                  for k, v in row.items()))
    if loss < best[0]:
      best = (loss, values)
    if it == iters or loss <= tol:
      break
    updates, state = opt.update(jnp.asarray(grad), state, theta)
    theta = optax.apply_updates(theta, updates)
  return best[1], history


def reference(source: str, probe: str):
  """(t [s], p [Pa]) of a data source: a shipped name or a CSV with t and a probe column."""
  if source in ("zhou-P", "buchner-P1"):
    s = data_mod.load(source)
  else:
    s = data_mod.load_csv(source, probe)
  return s.t, s.value


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(prog="python -m sph2p_jax.calibrate",
                               description="Fit gas_alpha (and delta) to a pressure series.")
  ap.add_argument("scene")
  ap.add_argument("--data", required=True, help="zhou-P, buchner-P1 or a CSV (t, PROBE)")
  ap.add_argument("--params", default="gas_alpha", help="gas_alpha[,delta]")
  ap.add_argument("--probe", default="P")
  ap.add_argument("--window", help="T0,T1 [s]")
  ap.add_argument("--iters", type=int, default=20)
  ap.add_argument("--lr", type=float, default=0.2)
  ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
  ap.add_argument("--out", default="runs/calibration")
  args = ap.parse_args(argv)
  try:
    cfg = config_mod.load_scene(args.scene, args.set)
    params = tuple(p.strip() for p in args.params.split(",") if p.strip())
    bad = [p for p in params if p not in PARAMS]
    if bad or not params:
      raise config_mod.ConfigError("--params", f"choose from {list(PARAMS)}, got {args.params!r}")
    window = None
    if args.window:
      try:
        window = tuple(float(v) for v in args.window.split(","))
        assert len(window) == 2 and window[0] < window[1]
      except (ValueError, AssertionError):
        raise config_mod.ConfigError("--window", f"must read T0,T1 with T0 < T1, got {args.window!r}") from None
    t_ref, p_ref = reference(args.data, args.probe)
    if not cfg["scene"]["air"] and "gas_alpha" in params:
      raise config_mod.ConfigError("scene.air", "gas_alpha acts on air: calibrate a two-phase scene")
    problem = Problem(cfg, args.probe, t_ref, p_ref, window, params)
  except (config_mod.ConfigError, data_mod.DataError, ValueError) as err:
    print(f"error: {err}", file=sys.stderr)
    return 2
  os.makedirs(args.out, exist_ok=True)
  start = {n: cfg["physics"][n] for n in params}
  if "gas_alpha" in start and start["gas_alpha"] <= 0:
    start["gas_alpha"] = 0.5
  print(f"calibrating {params} from {start} against {args.data} ({len(problem.t_ref)} points), "
        f"{problem.steps_per_interval} steps per {cfg['output']['every']} s interval")
  try:
    before = problem.value_and_grad(jnp.asarray([to_unconstrained(n, start[n]) for n in params]))
    best, history = fit(problem, start, args.iters, args.lr)
  except health.SimulationUnstable as err:
    print(f"unstable: {err}", file=sys.stderr)
    return 3
  after = problem.value_and_grad(jnp.asarray([to_unconstrained(n, best[n]) for n in params]))
  with open(os.path.join(args.out, "history.csv"), "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=list(history[0]))
    w.writeheader()
    w.writerows(history)
  with open(os.path.join(args.out, "calibrated.toml"), "w") as f:
    f.write(f"# fitted by sph2p_jax.calibrate against {args.data}, loss {after[0]:.6g} "
            f"(start {before[0]:.6g})\n[physics]\n")
    f.writelines(f"{n} = {best[n]!r}\n" for n in params)
  _figure(problem, before[2], after[2], start, best, os.path.join(args.out, "calibration.png"))
  print(f"best {best}: loss {before[0]:.6g} -> {after[0]:.6g}; wrote {args.out}/calibrated.toml")
  return 0


def _figure(problem, before, after, start, best, path):
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  fig, ax = plt.subplots(figsize=(7, 3.6))
  ax.plot(problem.t_ref, problem.p_ref / 1e3, "k.", ms=3, label="data")
  ax.plot(problem.times, before / 1e3, label=f"before {start}")
  ax.plot(problem.times, after / 1e3, label=f"after {best}")
  ax.set_xlabel("t [s]")
  ax.set_ylabel(f"{problem.probe_name} [kPa]")
  ax.legend(fontsize=7)
  fig.tight_layout()
  fig.savefig(path, dpi=130)
  plt.close(fig)


if __name__ == "__main__":
  sys.exit(main())
