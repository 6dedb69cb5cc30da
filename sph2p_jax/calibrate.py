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

The command runs ``staged_fit``: with ``--landscape`` the gradient stage starts from the
landscape's best point when that beats the start, and the result is the better of both
stages' best points; ``reliability`` judges the fit (gradient noise over the last
iterates, settling, a flat loss); the command line (``cli.calibrate_main``) writes
DIR/summary.json, calibrated.toml and history.csv with ``cli.write_calibration_report``
and draws its figures with plots.py.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from sph2p_jax.api import make_search
from sph2p_jax.io import config, data as data_mod, scene as scene_mod, spec as spec_mod
from sph2p_jax.measure import probes
from sph2p_jax.numerics import compiler, driver, health, integrator

PARAMS = ("gas_alpha", "delta")


def to_physical(name, theta):
  return jax.nn.softplus(theta) if name == "gas_alpha" else jax.nn.sigmoid(theta)


def to_unconstrained(name, value: float) -> float:
  if name == "gas_alpha":
    value = max(value, 1e-6)
    return float(value + math.log(-math.expm1(-value)))   # softplus^-1
  value = min(max(value, 1e-6), 1 - 1e-6)
  return float(math.log(value / (1 - value)))


PROBE_KINDS = ("pressure", "level", "maxz", "front", "velocity", "force")   # the spec.Probes tables


def _series_names(spec, kind: str) -> list:
  """The series (probes.csv columns) of a scene's probes of one kind: a velocity gauge's
  are its components (config.velocity_columns), every other probe's its name."""
  if kind == "velocity":
    return [c for p in spec.probes.velocity
            for c in config.velocity_columns(p.name, spec.scene.dim)]
  return [p.name for p in getattr(spec.probes, kind)]


def probe_names(spec) -> list:
  """Every probe series of a scene by name, sorted."""
  return sorted(n for kind in PROBE_KINDS for n in _series_names(spec, kind))


def probe_kind(spec, probe: str) -> str | None:
  """The kind of a scene's probe series (one of PROBE_KINDS; None where the scene has no
  series of that name)."""
  for kind in PROBE_KINDS:
    if probe in _series_names(spec, kind):
      return kind
  return None


def probe_unit(spec, probe: str) -> str:
  """The unit of a probe's series: Pa, m, m/s, or (a force) N/m in 2-D and N in 3-D."""
  kind = probe_kind(spec, probe)
  if kind in ("level", "maxz", "front"):
    return "m"
  if kind == "velocity":
    return "m/s"
  if kind == "force":
    return "N/m" if spec.scene.dim == 2 else "N"
  return "Pa"


def probe_scale(spec, physics, probe: str) -> tuple[float, str]:
  """(scale, unit) of a probe's series: the loss is the mean square of (run - data) /
  scale. H is the deepest water block's height, rho the water's rho0 and g |gravity|
  (``physics``, the built scene's): a pressure probe's scale is rho g H [Pa], a level's
  or a front's H [m], a velocity's sqrt(g H) [m/s], a force probe's rho g H times the
  length (2-D, N/m) or area (3-D, N) of its patch on the tank as built (the one the
  probe integrates over, ``probes.force_patch``), the hydrostatic force of a head H on
  it."""
  H = max(b.size[-1] for b in spec.scene.water)
  g = float(jnp.linalg.norm(physics.gravity))
  rho_g = float(physics.rho0_water) * g
  unit = probe_unit(spec, probe)
  if unit == "m":
    return H, unit
  if unit == "m/s":
    return (g * H) ** 0.5, unit
  for p in spec.probes.force:
    if p.name == probe:
      start, end = probes.force_patch(spec.scene, p)
      points, dA, _ = probes.patch_points(start, end, p.spacing or spec.scene.dp / 2)
      return rho_g * H * dA * len(points), unit
  return rho_g * H, unit


class Problem:
  """A scene, a probe and a reference series, with a differentiable loss of the params."""

  def __init__(self, cfg, probe: str, t_ref, p_ref, window, params=("gas_alpha",),
               capacity: float = 1.5):
    """cfg: the scene, a spec.RunSpec or a config dict (validated). Raises
    config.ConfigError on output.every before anything is built or run where the run
    has no output instant to compare at."""
    self.spec, self.params = spec_mod.of(cfg), tuple(params)
    every, t_end = self.spec.output.every, self.spec.time.t_end
    if every > t_end * (1 + 1e-9):
      raise config.ConfigError(
          "output.every", f"{every:g} s is longer than time.t_end = {t_end:g} s: the "
          "calibration compares the probe with the data at the output instants (every, "
          "2 every, ... t_end); make output.every at most time.t_end")
    self.sc = scene_mod.build(self.spec)
    self.search = make_search(self.sc)
    fns = probes.from_config(self.spec, self.sc.physics)
    if probe not in fns:
      raise ValueError(f"probe {probe!r} is not in the scene (probes: {sorted(fns)})")
    self.probe_name = probe
    self.times = np.arange(1, int(round(t_end / every)) + 1) * every
    self.scale, self.unit = probe_scale(self.spec, self.sc.physics, probe)
    self._recent = []      # (physical values, result) of the last evaluations
    self.set_reference(t_ref, p_ref, window)
    self.capacity = capacity
    self.nbrs = self.search.allocate_for_rollout(self.sc.state.position, capacity)
    self.steps_per_interval = self._estimate_steps()
    self._value_and_grad = self._batched = None
    # progress(t): called with the simulated time of the forward runs (landscape,
    # _forward) at each output instant; set before their first call (it is compiled in)
    self.progress = None

  def set_reference(self, t_ref, p_ref, window=None):
    """Point the loss at other data (the points inside ``window``), keeping the compiled code.

    The data enter the compiled gradient and landscape as arguments, not constants: new
    data with as many points in the window reuse them; another count compiles once more.
    The data need not be sorted in time (the run is interpolated at their instants), but
    must be finite: a NaN would make the loss NaN after the whole fit (ValueError).
    """
    t_end = self.times[-1]
    lo, hi = window if window is not None else (0.0, t_end)
    t_ref, p_ref = np.asarray(t_ref, float), np.asarray(p_ref, float)
    bad = ~(np.isfinite(t_ref) & np.isfinite(p_ref))
    if bad.any():
      i = int(np.argmax(bad))
      raise ValueError(f"the data are not finite at point {i} (t = {t_ref[i]} s, value "
                       f"{p_ref[i]}): give finite numbers")
    keep = (t_ref >= max(lo, self.times[0])) & (t_ref <= min(hi, self.times[-1]))
    if keep.sum() < 2:
      raise ValueError(f"fewer than two data points inside the window [{lo}, {hi}] s "
                       f"and the run's span [{self.times[0]:.3g}, {t_end:.6g}] s")
    self.t_ref, self.p_ref = t_ref[keep], p_ref[keep]
    self._recent = []

  def with_params(self, params):
    """The same scene, probe and data fitting other parameters (``PARAMS``).

    Shares the scene, the neighbour list and the step sizing (no forward run); the
    gradient and landscape of the new parameter set compile on first use.
    """
    bad = [p for p in params if p not in PARAMS]
    if bad or not params:
      raise ValueError(f"params: choose from {list(PARAMS)}, got {params!r}")
    other = copy.copy(self)
    other.params, other._value_and_grad, other._batched, other._recent = (
        tuple(params), None, None, [])
    return other

  def _reference(self):
    dtype = self.sc.physics.delta.dtype
    return jnp.asarray(self.t_ref, dtype), jnp.asarray(self.p_ref, dtype)

  def _estimate_steps(self) -> int:
    """Steps per output interval: a forward run's largest count, with 25% to spare.
    Raises health.SimulationUnstable where the scene as given (the fit's start) fails."""
    counts = []
    runner = driver.Runner(self.sc.physics, self.search, self.sc.limits, 16)
    st, nb = self.sc.state, runner.allocate(self.sc.state)
    hl = health.initial(0.0, st.density.dtype)
    for t in self.times:
      s0 = int(st.step)
      st, nb, hl = runner.advance_to(st, nb, hl, float(t))
      if int(hl.cause):
        raise health.SimulationUnstable(
            driver.diagnostic(st, hl, self.sc.limits, self.sc.physics))
      counts.append(int(st.step) - s0)
    return int(math.ceil(1.25 * max(counts))) + 2

  def physics_for(self, theta):
    ph = self.sc.physics
    return ph.replace(**{n: to_physical(n, theta[i]).astype(ph.delta.dtype)
                         for i, n in enumerate(self.params)})

  def series(self, physics, state=None):
    """Probe values at the output instants, plus (overflowed, cause, the time reached at
    each instant [T]): one ``integrator.rollout`` of K steps an instant, checkpointed for
    reverse mode, from ``state`` (default the scene's; benchmarks/calibration_twin.py
    perturbs it). A run short of steps at one instant can reach the next with the steps
    it has to spare there: its value at the first is then read early, which only the
    time reached at every instant tells (``_checked``)."""
    probe = probes.from_config(self.spec, physics)[self.probe_name]
    st = self.sc.state if state is None else state
    carry = (st, self.nbrs, health.initial(0.0, st.density.dtype))
    (st, nbrs, hl), (values, reached) = integrator.rollout(
        integrator.make_step(physics, self.search, self.sc.limits), carry,
        jnp.asarray(self.times, st.density.dtype), self.steps_per_interval,
        save=lambda c: (probe(c[0]), c[0].time), checkpoint=True)
    return values, (nbrs.did_buffer_overflow, hl.cause, reached)

  def loss_of_series(self, values, t_ref=None, p_ref=None):
    """The loss of a probe series at the output instants (docs/calibration.md).

    t_ref, p_ref: the data (default: the problem's, inside its window).
    """
    t_ref = self.t_ref if t_ref is None else t_ref
    p_ref = self.p_ref if p_ref is None else p_ref
    sim = jnp.interp(jnp.asarray(t_ref, values.dtype),
                     jnp.asarray(self.times, values.dtype), values)
    err = (sim - jnp.asarray(p_ref, values.dtype)) / self.scale
    return jnp.mean(err**2)

  def loss_fn(self, theta, t_ref=None, p_ref=None):
    values, aux = self.series(self.physics_for(theta))
    return self.loss_of_series(values, t_ref, p_ref), (values, aux)

  def landscape(self, candidates):
    """Loss and probe series of many parameter sets, evaluated as one ``jax.vmap``.

    candidates [C, P]: physical values, in the order of ``self.params``. Forward only.
    Every time step is one vmapped step of all candidates; what is not vmapped is the
    neighbour-list rebuild decision, taken once for the batch (rebuild every member when
    any particle of any member has moved more than half the skin). Under a plain vmap,
    jax-md's rebuild test is a select and every member would rebuild at every step; a
    list rebuilt early is still exact, so each member's physics is the unbatched one up
    to summation order. With several devices (``jax.devices()``) the candidates are
    sharded over them with ``jax.sharding`` (padded to a multiple of the device count).
    A member whose list overflowed or that ran short of steps is evaluated again on its
    own, forward only (``_forward`` resizes and redoes); an unstable one gets loss inf.
    Returns (losses [C], series [C, T], a description of how it ran).
    """
    cand = np.atleast_2d(np.asarray(candidates, float))
    if cand.shape[1] != len(self.params):
      raise ValueError(f"candidates must have {len(self.params)} columns ({self.params})")
    dtype = self.sc.physics.delta.dtype
    thetas = np.array([[to_unconstrained(n, v) for n, v in zip(self.params, row)]
                       for row in cand])
    devices = jax.devices()
    pad = (-len(thetas)) % len(devices)
    thetas = jnp.asarray(np.concatenate([thetas, np.repeat(thetas[-1:], pad, axis=0)]), dtype)
    if len(devices) > 1:
      from jax.sharding import Mesh, NamedSharding, PartitionSpec
      mesh = Mesh(np.asarray(devices), ("candidates",))
      thetas = jax.device_put(thetas, NamedSharding(mesh, PartitionSpec("candidates")))
    losses, values, (overflow, cause, reached) = self._batched_fn()(thetas, *self._reference())
    n = len(cand)
    losses, values = np.array(losses)[:n], np.array(values)[:n]
    failed = np.asarray(cause)[:n] != 0           # a failed member stops where it failed
    redo = (np.asarray(overflow)[:n].astype(bool)
            | (self._short(np.asarray(reached)[:n]).any(axis=-1) & ~failed))
    unstable = ~redo & failed
    losses[unstable], values[unstable] = np.inf, np.nan
    for i in np.nonzero(redo)[0]:
      try:
        losses[i], values[i] = self._forward(jnp.asarray(thetas[i], dtype))
      except health.SimulationUnstable:
        losses[i], values[i] = np.inf, np.nan
    return losses, values, f"jax.vmap over {len(thetas)} candidates on {len(devices)} device(s)"

  def _batched_losses(self, thetas, t_ref, p_ref):
    """(losses [C], series [C, T], (overflowed, cause, final time) [C]) of thetas [C, P]:
    one ``integrator.rollout`` of ``integrator.make_batched_step``."""
    C = thetas.shape[0]
    physics = jax.vmap(self.physics_for)(thetas)
    probe = jax.vmap(lambda st, ph: probes.from_config(self.spec, ph)[self.probe_name](st))
    bcast = lambda tree: jax.tree.map(lambda x: jnp.broadcast_to(x, (C,) + jnp.shape(x)), tree)
    st0 = self.sc.state
    init = (bcast(st0), bcast(self.nbrs), bcast(health.initial(0.0, st0.density.dtype)))
    progress = self.progress

    def save(c):
      if progress is not None:            # the batch's time at each output instant
        jax.debug.callback(progress, jnp.min(c[0].time))
      return probe(c[0], physics), c[0].time

    (st, nb, hl), (values, reached) = integrator.rollout(
        integrator.make_batched_step(physics, self.search, self.sc.limits), init,
        jnp.asarray(self.times, st0.density.dtype), self.steps_per_interval, save=save)
    values = values.T                                             # [C, T]
    return (jax.vmap(lambda v: self.loss_of_series(v, t_ref, p_ref))(values), values,
            (nb.did_buffer_overflow, hl.cause, reached.T))

  def _batched_fn(self):
    """The compiled ``_batched_losses``, kept while the list and the step count stand
    (a zoom's levels call the landscape again and again with as many candidates: one
    compile for all of them); a resize (``_checked``) makes it stale."""
    if self._batched is None:
      self._batched = compiler.jit(self._batched_losses)
    return self._batched

  def _forward(self, theta):
    """(loss, probe series) of one parameter set, forward only: the batched rollout of one
    member, redone (driver.retry) on a list 1.5x larger while the list overflowed or with
    1.5x the steps an instant while the run ended short, as ``value_and_grad`` does,
    without compiling a gradient. Raises health.SimulationUnstable."""
    def attempt(i):
      losses, values, (overflow, cause, reached) = self._batched_fn()(
          jnp.asarray(theta)[None], *self._reference())
      redo = self._checked(bool(overflow[0]), int(cause[0]), np.asarray(reached[0]), theta)
      return (None, redo) if redo else ((float(losses[0]), np.asarray(values[0])), None)

    return driver.retry(attempt)

  def _short(self, reached) -> np.ndarray:
    """[..., T] bool: the output instants a rollout fell short of, from ``reached``
    [..., T], the time reached at each (a run short at one instant may reach the later
    ones), by the driver's rule for a clock at an instant (driver.reached_tolerance)."""
    every = self.spec.output.every
    return np.asarray(reached) < self.times - driver.reached_tolerance(every)

  def _checked(self, overflowed: bool, cause: int, reached, theta) -> str | None:
    """After a rollout of ``theta`` (``reached``: the time reached at each instant):
    where the list overflowed, a larger one (capacity x 1.5); else where a health check
    failed, health.SimulationUnstable; else where the rollout fell short of any instant,
    1.5x the steps an instant. A resize makes the compiled gradient stale. Returns why
    the rollout is to be redone (None: it stands)."""
    if overflowed:
      self.capacity *= 1.5
      self.nbrs = self.search.allocate_for_rollout(self.sc.state.position, self.capacity)
      self._value_and_grad = self._batched = None
      return "the neighbour list overflowed"
    reached = np.asarray(reached)
    if cause:
      raise health.SimulationUnstable(
          driver.failure(float(reached[-1]), -1, cause, [], self.physics_for(theta)))
    short = self._short(reached)
    if short.any():
      first = int(np.argmax(short))
      self.steps_per_interval = int(self.steps_per_interval * 1.5) + 1
      self._value_and_grad = self._batched = None
      return (f"the rollout fell short of {self.times[first]:.6g} s (reached "
              f"{reached[first]:.6g} s)")
    return None

  def value_and_grad(self, theta):
    """(loss, grad, probe series) with overflow and health checked; host-side driver.

    The last few results are kept by parameter value, so re-evaluating the start or the
    best iterate of a fit (for its report) costs nothing.
    """
    theta = jnp.asarray(theta, self.sc.physics.delta.dtype)
    values = np.array([float(to_physical(n, theta[i])) for i, n in enumerate(self.params)])
    for seen, result in self._recent:
      if np.allclose(seen, values, rtol=1e-9, atol=1e-12):
        return result
    result = self._evaluate(theta)
    self._recent = (self._recent + [(values, result)])[-4:]
    return result

  def _evaluate(self, theta):
    """value_and_grad of the loss, redone (driver.retry) on a list 1.5x larger while the
    list overflowed, or with 1.5x the steps an instant while the run ended short."""
    def attempt(i):
      if self._value_and_grad is None:
        self._value_and_grad = compiler.jit(jax.value_and_grad(self.loss_fn, has_aux=True))
      (loss, (values, aux)), grad = self._value_and_grad(theta, *self._reference())
      overflow, cause, reached = aux
      redo = self._checked(bool(overflow), int(cause), np.asarray(reached), theta)
      return (None, redo) if redo else ((float(loss), np.asarray(grad), np.asarray(values)), None)

    return driver.retry(attempt)


class Remembered:
  """A Problem whose forward evaluations (``landscape``) are kept on file
  (io.evaluations: DIR/evaluations.csv): points on file are not run again, new ones are
  appended as each batch ends. Everything else (``value_and_grad``, ``times``, ...) is
  the Problem's; ``problem`` itself runs a point again whatever the file holds (the
  zoom's best point re-run alone, ``note_reproducibility``)."""

  def __init__(self, problem: Problem, out_dir: str):
    from sph2p_jax.io import evaluations, output
    code = output.provenance()
    key = evaluations.fingerprint(
        scene=problem.spec.to_toml(), probe=problem.probe_name, t_ref=problem.t_ref,
        p_ref=problem.p_ref, times=problem.times, params=problem.params,
        code=[code["version"], code["git_commit"], code["source_sha256"]])
    self.problem = problem
    self.file = evaluations.EvaluationFile(out_dir, key, problem.params, problem.times)

  def __getattr__(self, name):
    return getattr(self.problem, name)

  def landscape(self, candidates):
    """``Problem.landscape`` of the candidates not on file; the rest read back."""
    cand = np.atleast_2d(np.asarray(candidates, float))
    held = [self.file.find(c) for c in cand]
    new = [i for i, h in enumerate(held) if h is None]
    losses, series = np.empty(len(cand)), np.full((len(cand), len(self.problem.times)), np.nan)
    how = f"{len(cand) - len(new)} of {len(cand)} from {self.file.path}"
    if new:
      got, got_series, ran = self.problem.landscape(cand[new])
      self.file.append(cand[new], got, got_series)
      losses[new], series[new] = got, got_series
      how = ran if len(new) == len(cand) else f"{ran}; {how}"
    for i, h in enumerate(held):
      if h is not None:
        losses[i], series[i] = h
    return losses, series, how


def fit(problem: Problem, start: dict, iters: int = 30, lr: float = 0.1, log=print,
        tol: float = 0.0):
  """Adam in the unconstrained space; returns (best params, history rows).

  An iterate whose run becomes unstable is logged (loss inf, its cause) and not taken:
  the parameters go back half way towards the best iterate and Adam goes on from there.
  Instability at the start raises ``health.SimulationUnstable``.
  """
  import optax
  theta = jnp.asarray([to_unconstrained(n, start[n]) for n in problem.params],
                      problem.sc.physics.delta.dtype)
  opt = optax.adam(lr)
  state = opt.init(theta)
  history = []
  best = (np.inf, None, None)
  for it in range(iters + 1):
    t0 = time.perf_counter()
    values = {n: float(to_physical(n, theta[i])) for i, n in enumerate(problem.params)}
    try:
      loss, grad, _ = problem.value_and_grad(theta)
      unstable = ""
    except health.SimulationUnstable as err:
      if best[2] is None:
        raise
      loss, grad, unstable = np.inf, np.full(len(problem.params), np.nan), str(err)
    row = {"iter": it, "loss": loss, **values,
           **{f"grad_{n}": float(grad[i]) for i, n in enumerate(problem.params)},
           "wall_s": time.perf_counter() - t0}
    history.append(row)
    log("  ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                  for k, v in row.items()) + (f"  unstable: {unstable}" if unstable else ""))
    if loss < best[0]:
      best = (loss, values, theta)
    if it == iters or loss <= tol:
      break
    if unstable:
      theta = 0.5 * (theta + best[2])
      continue
    updates, state = opt.update(jnp.asarray(grad), state, theta)
    theta = optax.apply_updates(theta, updates)
  return best[1], history


REFINEMENTS = ("gradient", "zoom")     # the second stage of staged_fit

# The physical range of each parameter, for the candidates of ``zoom``
BOUNDS = {"gas_alpha": (0.0, math.inf), "delta": (1e-6, 1.0 - 1e-6)}


ZOOM_SWEEPS = ("grid", "axes")    # how a zoom level covers several parameters


def zoom(problem, center: dict, width: dict, levels: int = 4, candidates: int = 5,
         center_loss: float | None = None, log=print, sweep: str = "grid", known=()):
  """Derivative-free refinement: successive landscapes around the best point so far.

  Each level evaluates ``candidates`` points per parameter spanning center +- width
  (clipped to ``BOUNDS``), moves the centre to the lowest finite loss seen so far and
  divides the width by (candidates - 1) / 2, so the next level's span is this level's
  spacing. With several parameters, ``sweep`` says how a level covers them:
  "grid", the product grid (candidates**P points, one ``problem.landscape``, one vmap);
  "axes", one parameter after the other, each a line of ``candidates`` points through
  the best point so far (P landscapes of candidates - 1 new points: a coordinate
  search, 8 runs a level for two parameters where the grid needs 24). Points evaluated
  before (the centre, when ``center_loss`` is given, the ``known`` (values [P], loss)
  pairs, a coarse landscape's, and earlier levels' points) are not redone; a known
  point better than the centre becomes the best so far. Meant after a coarse
  landscape, with ``width`` its spacing: where the
  loss through an impact is rough on scales below that spacing, its gradient does not
  give the trend (docs/calibration.md, the twin of issue 16), the losses themselves do.
  Returns (best values, best loss, rows: one per level, {level, the best values so far,
  loss, width_NAME, evaluated, wall_s}).
  """
  names = tuple(problem.params)
  if candidates < 3 or candidates % 2 == 0:
    raise ValueError(f"candidates must be odd and >= 3, got {candidates}")
  if sweep not in ZOOM_SWEEPS:
    raise ValueError(f"sweep must be one of {ZOOM_SWEEPS}, got {sweep!r}")
  if set(center) != set(names) or set(width) != set(names):
    raise ValueError(f"center and width need exactly the parameters {names}")
  best = {n: float(center[n]) for n in names}
  best_loss = np.inf if center_loss is None else float(center_loss)
  width = {n: float(width[n]) for n in names}
  rows = []
  seen = [] if center_loss is None else [np.array([best[n] for n in names])]
  for values, loss in known:
    seen.append(np.asarray(values, float).reshape(len(names)))
    if np.isfinite(loss) and float(loss) < best_loss:
      best, best_loss = dict(zip(names, map(float, seen[-1]))), float(loss)

  def evaluate(grid):
    """Scores the points of ``grid`` [G, P] not seen before; moves the best point."""
    nonlocal best, best_loss
    grid = np.unique(grid, axis=0)
    new = [not any(np.allclose(g, p, rtol=0, atol=1e-12) for p in seen) for g in grid]
    grid = grid[np.asarray(new, bool)]
    if not len(grid):
      return 0
    losses = np.asarray(problem.landscape(grid)[0], float)
    seen.extend(grid)
    finite = np.isfinite(losses)
    if finite.any() and losses[finite].min() < best_loss:
      i = int(np.argmin(np.where(finite, losses, np.inf)))
      best, best_loss = dict(zip(names, map(float, grid[i]))), float(losses[i])
    return len(grid)

  line = lambda n: np.clip(best[n] + width[n] * np.linspace(-1.0, 1.0, candidates),
                           *BOUNDS[n])
  for level in range(1, levels + 1):
    t0 = time.perf_counter()
    if sweep == "grid" or len(names) == 1:
      axes = [line(n) for n in names]
      evaluated = evaluate(np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")],
                                    axis=1))
    else:
      evaluated = 0
      for n in names:
        grid = np.array([[best[m] for m in names]] * candidates, float)
        grid[:, names.index(n)] = line(n)
        evaluated += evaluate(grid)
    if not evaluated:
      break
    rows.append({"level": level, **{n: best[n] for n in names}, "loss": best_loss,
                 **{f"width_{n}": width[n] for n in names}, "evaluated": evaluated,
                 "wall_s": time.perf_counter() - t0})
    log(f"zoom level {level}: {evaluated} candidates within +-{width} -> best {best} "
        f"loss {best_loss:.6g}")
    width = {n: w * 2.0 / (candidates - 1) for n, w in width.items()}
  return best, best_loss, rows


def zoom_widths(names, landscape_values, centre: dict, given: dict | None = None) -> dict:
  """The first half-widths of a staged zoom: gas_alpha's the landscape's spacing next to
  the centre (a landscape of one value: half the centre's value, at least 0.1); every
  other parameter's its centre value, so that the first level spans [0, 2 x] of it
  (clipped to BOUNDS): a start off by a factor of two either way is inside. ``given``
  (NAME -> half-width > 0) overrides either."""
  given = dict(given or {})
  bad = [n for n in given if n not in names]
  if bad:
    raise ValueError(f"zoom widths for {bad}: not among the fitted parameters {tuple(names)}")
  if any(not (float(w) > 0 and math.isfinite(float(w))) for w in given.values()):
    raise ValueError(f"zoom widths must be finite and > 0, got {given}")
  out = {}
  for n in names:
    if n in given:
      out[n] = float(given[n])
    elif n == "gas_alpha":
      others = np.abs(np.unique(np.asarray(landscape_values, float)) - centre[n])
      others = others[others > 1e-12]
      out[n] = float(others.min()) if len(others) else max(0.5 * centre[n], 0.1)
    else:
      out[n] = float(centre[n])
  return out


# Reliability criteria of a fit (docs/calibration.md, "Staged fit and reliability")
NOISE_WINDOW = 5        # the last finite iterates judged for gradient noise
NOISE_RATIO = 1.0       # noisy: the gradients mispredict the loss changes by more than them
SETTLED_SPREAD = 0.05   # settled: the last three iterates within 5 % of their mean
FLAT_RTOL = 0.05        # flat: the loss range at most 5 % of the largest loss ...
FLAT_ATOL = 1e-4        # ... or at most 1e-4 (an RMS misfit of 1 % of rho g H)
FLAT_MIN_SPAN = 0.1     # flatness is judged over points spanning >= 10 % of a parameter
SCALE_FLOOR = 0.1       # a parameter's scale, for spreads and spans: |value|, at least this


@dataclasses.dataclass
class Calibration:
  """What ``staged_fit`` found: both stages' best points, the one chosen, the reliability."""
  params: tuple
  start: dict
  start_loss: float
  fit_start: dict
  fit_start_from: str        # "start" or "landscape"
  history: list
  fit_best: dict
  fit_best_loss: float
  landscape: dict | None     # candidates, losses, best, best_loss (None without a landscape)
  best: dict
  best_loss: float
  best_from: str             # "gradient fit", "zoom" or "landscape"
  reliability: dict
  refine: str = "gradient"   # the second stage: "gradient" (Adam) or "zoom"

  def summary(self) -> dict:
    """A JSON-ready dict (non-finite numbers as null)."""
    return finite_or_none({k: v for k, v in dataclasses.asdict(self).items()
                            if k != "history"} | {"iterations": len(self.history) - 1})


def finite_or_none(x):
  if isinstance(x, dict):
    return {k: finite_or_none(v) for k, v in x.items()}
  if isinstance(x, (list, tuple)):
    return [finite_or_none(v) for v in x]
  if isinstance(x, (float, np.floating)):
    return float(x) if math.isfinite(x) else None
  if isinstance(x, (np.integer, np.bool_)):
    return x.item()
  return x


def staged_fit(problem, start: dict, iters: int = 20, lr: float = 0.2, landscape=None,
               log=print, tol: float = 0.0, refine: str = "gradient",
               levels: int = 4, widths: dict | None = None,
               start_loss: float | None = None) -> Calibration:
  """Coarse to fine: ``fit`` (or ``zoom``) from the better of ``start`` and a landscape's
  best point.

  landscape: None or (candidates [C, P] physical values in the order of
  ``problem.params``, losses [C]), as ``Problem.landscape`` gives them. The start is
  evaluated first (``start_loss`` when the caller has it; a gradient run is served from
  the recent results if it was just evaluated); where the
  landscape's lowest finite loss is below it, or the start is unstable, Adam starts from
  the landscape's best point. The result's ``best`` is the lower of the fit's best
  iterate and the landscape's best point: never worse than what either stage found.

  refine: "gradient" (Adam, ``iters`` iterations at ``lr``) or "zoom" (``levels`` levels
  of ``zoom`` around that point, its first half-widths ``zoom_widths``, ``widths``
  overriding them; needs a landscape over gas_alpha; with delta too, each level sweeps
  one parameter after the other, ``sweep="axes"``). The zoom's history rows are
  its levels (level 0 the centre; ``evaluated`` the points a level scored), their
  gradients NaN: the reliability then judges
  the loss range and the last three levels' settling, and reports the zoom's last
  half-widths (``zoom_width``).
  """
  names = tuple(problem.params)
  if refine not in REFINEMENTS:
    raise ValueError(f"refine must be one of {REFINEMENTS}, got {refine!r}")
  if refine == "zoom" and (landscape is None or "gas_alpha" not in names):
    raise ValueError("the zoom refines from a landscape over gas_alpha: give a landscape "
                     "and gas_alpha among the params")
  if widths and refine != "zoom":
    raise ValueError("widths are the zoom's: give them with refine='zoom'")
  dtype = problem.sc.physics.delta.dtype
  land, cand, losses = None, None, None
  if landscape is not None:
    cand = np.atleast_2d(np.asarray(landscape[0], float))
    losses = np.asarray(landscape[1], float)
    land = {"candidates": [dict(zip(names, map(float, row))) for row in cand],
            "losses": [float(v) for v in losses], "best": None, "best_loss": math.inf,
            "best_index": None}
    if np.isfinite(losses).any():
      i = int(np.argmin(np.where(np.isfinite(losses), losses, np.inf)))
      land["best"], land["best_loss"] = dict(zip(names, map(float, cand[i]))), float(losses[i])
      land["best_index"] = i
  try:
    # the zoom needs no gradient: its start is a forward run (where that fails, the
    # gradient's run, which says why)
    if start_loss is None:
      start_loss = (float(problem.landscape([[start[n] for n in names]])[0][0])
                    if refine == "zoom" else math.nan)
    if not np.isfinite(start_loss):
      start_loss = problem.value_and_grad(
          jnp.asarray([to_unconstrained(n, start[n]) for n in names], dtype))[0]
  except health.SimulationUnstable as err:
    if land is None or land["best"] is None:
      raise
    start_loss = math.inf
    log(f"the start {start} is unstable ({err})")
  fit_start, fit_from = dict(start), "start"
  if land is not None and land["best"] is not None and land["best_loss"] < start_loss:
    fit_start, fit_from = dict(land["best"]), "landscape"
    log(f"the landscape's best point {fit_start} (loss {land['best_loss']:.6g}) is better "
        f"than the start {start} (loss {start_loss:.6g}): the "
        f"{'zoom' if refine == 'zoom' else 'gradient stage'} starts there")
  zoom_width = None
  if refine == "zoom":
    width = zoom_widths(names, cand[:, names.index("gas_alpha")], fit_start, widths)
    centre_loss = land["best_loss"] if fit_from == "landscape" else start_loss
    no_grad = {f"grad_{n}": math.nan for n in names}
    history = [{"iter": 0, "loss": float(centre_loss), **fit_start, **no_grad,
                "evaluated": 0, "wall_s": 0.0}]
    fit_best, _, rows = zoom(problem, fit_start, width, levels=levels,
                             center_loss=centre_loss, log=log, sweep="axes",
                             known=list(zip(cand, losses)))
    history += [{"iter": r["level"], "loss": r["loss"], **{n: r[n] for n in names},
                 **no_grad, "evaluated": r["evaluated"], "wall_s": r["wall_s"]}
                for r in rows]
    zoom_width = {n: rows[-1][f"width_{n}"] for n in names} if rows else width
    stage = "zoom"
  else:
    fit_best, history = fit(problem, fit_start, iters, lr, log, tol)
    stage = "gradient fit"
  fit_best_loss = min(r["loss"] for r in history)
  best, best_loss, best_from = dict(fit_best), float(fit_best_loss), stage
  if land is not None and land["best"] is not None and land["best_loss"] < fit_best_loss:
    best, best_loss, best_from = dict(land["best"]), land["best_loss"], "landscape"
  extra = [] if land is None else list(zip(cand, losses))
  if fit_from == "landscape":
    extra.append(([start[n] for n in names], start_loss))
  rel = reliability(history, names, extra, tol=tol)
  if zoom_width is not None:
    rel["zoom_width"] = zoom_width
  return Calibration(names, dict(start), float(start_loss), fit_start, fit_from, history,
                     dict(fit_best), float(fit_best_loss), land, best, best_loss, best_from,
                     rel, refine)


def reliability(history, params, points=(), window: int = NOISE_WINDOW, tol: float = 0.0):
  """How far a fit's result can be trusted, from its history rows (``fit``).

  points: other evaluated (values [P], loss) pairs, for example a landscape's. Judged:
  - the gradient's spread, per parameter, over the last ``window`` finite iterates: its
    values, min, max, mean, std and sign changes (d loss / d theta, theta unconstrained);
  - its consistency with the loss: between consecutive iterates of that window the
    gradients predict the loss change 0.5 (g_i + g_i+1) . (theta_i+1 - theta_i)
    (trapezoid rule: exact for a quadratic loss); "noisy" when the RMS error of those
    predictions exceeds NOISE_RATIO x the RMS of the measured changes, i.e. the
    gradient's noise exceeds its systematic part. A smooth fit crossing its minimum has
    std > |mean| and sign changes too, and passes this test; not judged with fewer than
    three finite iterates or where the loss changed by less than 1e-6 of itself.
  - settling: the spread (max - min) / max(|mean|, SCALE_FLOOR) of the last three
    iterates of finite loss (a zoom's last three levels) of each parameter; settled when
    <= SETTLED_SPREAD, or when the fit stopped at ``tol`` (the floor: near a bound at 0
    a spread relative to the mean is large by construction).
  - flatness: over every finite point (iterates and ``points``), flat when the loss range
    is <= max(FLAT_RTOL x the largest loss, FLAT_ATOL) while the points span at least
    FLAT_MIN_SPAN of some parameter (of its largest |value|, at least SCALE_FLOOR); not judged
    when they span less.
  Returns a dict of those numbers, the criteria and ``warnings`` (sentences).
  """
  params = tuple(params)
  rows = [r for r in history if np.isfinite(r["loss"])
          and all(np.isfinite(r[f"grad_{n}"]) for n in params)]
  out = {"criteria": {"noise_window": window, "noise_ratio": NOISE_RATIO,
                      "settled_spread": SETTLED_SPREAD, "scale_floor": SCALE_FLOOR,
                      "flat_rtol": FLAT_RTOL, "flat_atol": FLAT_ATOL,
                      "flat_min_span": FLAT_MIN_SPAN},
         "gradient": {}, "consistency": None, "noisy": None, "iterates": {},
         "settled": None, "flat": None,
         "warnings": []}
  warn = out["warnings"].append
  last = rows[-window:]
  for n in params:
    g = np.array([r[f"grad_{n}"] for r in last])
    signs = np.sign(g[g != 0])
    out["gradient"][n] = {
        "last": g.tolist(), "min": float(g.min()) if len(g) else math.nan,
        "max": float(g.max()) if len(g) else math.nan,
        "mean": float(g.mean()) if len(g) else math.nan,
        "std": float(g.std(ddof=1)) if len(g) > 1 else math.nan,
        "sign_changes": int(np.sum(signs[1:] != signs[:-1]))}
  if len(last) >= 3:
    theta = np.array([[to_unconstrained(n, r[n]) for n in params] for r in last])
    g = np.array([[r[f"grad_{n}"] for n in params] for r in last])
    loss = np.array([r["loss"] for r in last])
    change = np.diff(loss)
    predicted = 0.5 * np.sum((g[1:] + g[:-1]) * np.diff(theta, axis=0), axis=1)
    rms = lambda x: float(np.sqrt(np.mean(np.square(x))))
    floor = 1e-6 * float(np.abs(loss).max()) + 1e-15
    judged = max(rms(change), rms(predicted)) > floor
    ratio = rms(predicted - change) / max(rms(change), floor) if judged else None
    out["consistency"] = {"iterates": len(last), "loss_change_rms": rms(change),
                          "predicted_change_rms": rms(predicted),
                          "error_rms": rms(predicted - change), "ratio": ratio}
    out["noisy"] = None if ratio is None else bool(ratio > NOISE_RATIO)
    if out["noisy"]:
      spread = "; ".join(
          f"d loss/d {n} {gi['min']:.3g} to {gi['max']:.3g} (mean {gi['mean']:.3g}, std "
          f"{gi['std']:.3g}, {gi['sign_changes']} sign changes)"
          for n, gi in out["gradient"].items())
      warn(f"gradient noise exceeds its mean: between the last {len(last)} iterates the "
           f"gradients predict loss changes of {rms(predicted):.3g} (RMS) where the loss "
           f"changed by {rms(change):.3g}, an error {ratio:.3g} times the change; {spread}. "
           f"The gradient does not give the loss's trend here: prefer the landscape's best "
           f"point, a shorter --window or a smaller --lr")
  # settling is the iterates' own: judged on a zoom's levels too (their gradients NaN)
  tail = [r for r in history if np.isfinite(r["loss"])][-3:]
  if len(tail) == 3:
    stopped = history[-1]["loss"] <= tol
    out["settled"] = True
    for n in params:
      v = np.array([r[n] for r in tail])
      spread = float(np.ptp(v) / max(abs(v.mean()), SCALE_FLOOR))
      out["iterates"][n] = {"last3": v.tolist(), "spread": spread}
      if spread > SETTLED_SPREAD and not stopped:
        out["settled"] = False
        warn(f"not settled: the last three iterates of {n} ({', '.join(f'{x:.4g}' for x in v)}) "
             f"spread over {spread:.1%} of their mean (at least {SCALE_FLOOR:g}; "
             f"> {SETTLED_SPREAD:.0%})")
  pts = [([r[n] for n in params], r["loss"]) for r in history if np.isfinite(r["loss"])]
  pts += [(list(np.atleast_1d(v)), float(l)) for v, l in points if np.isfinite(l)]
  if len(pts) >= 2:
    vals = np.array([v for v, _ in pts], float)
    loss = np.array([l for _, l in pts], float)
    spans = {n: [float(vals[:, j].min()), float(vals[:, j].max())] for j, n in enumerate(params)}
    judged = any(np.ptp(vals[:, j]) >= FLAT_MIN_SPAN * max(np.abs(vals[:, j]).max(), SCALE_FLOOR)
                 for j in range(len(params)))
    lrange = float(loss.max() - loss.min())
    flat = bool(judged and lrange <= max(FLAT_RTOL * loss.max(), FLAT_ATOL))
    out["loss_range"] = {"points": len(pts), "min": float(loss.min()),
                         "max": float(loss.max()), "range": lrange,
                         "relative": lrange / loss.max() if loss.max() > 0 else 0.0,
                         "span": spans, "judged": bool(judged)}
    out["flat"] = flat if judged else None
    if flat:
      where = ", ".join(f"{n} {lo:.4g}-{hi:.4g}" for n, (lo, hi) in spans.items())
      warn(f"loss flat in the window: over {len(pts)} evaluated points ({where}) it varies "
           f"by {lrange:.3g}, {out['loss_range']['relative']:.1%} of its largest value "
           f"{loss.max():.3g} (flat: <= {FLAT_RTOL:.0%} of it or <= {FLAT_ATOL:g}). The data "
           f"in the window hardly depend on these parameters (no impact in it?): the fitted "
           f"values are not determined by them")
  return out


def note_reproducibility(result: Calibration, loss_alone: float) -> dict:
  """Adds to ``result.reliability`` how far the best point's loss reproduces: the zoom
  scored it inside a vmapped batch, ``loss_alone`` is the loss of the same point run on
  its own (the command's "after" curve). In float32 the two differ by the round-off of
  another summation order, which after an impact parts the trajectories (the twin of
  docs/calibration.md: about 1e-3). When the zoom's gain over the landscape's best point
  is within that spread, the landscape's best point answers as well and a warning says
  so. Returns the entry ``reproducibility``."""
  rel = result.reliability
  in_batch = float(result.best_loss)
  spread = abs(float(loss_alone) - in_batch) if math.isfinite(loss_alone) else math.inf
  entry = {"loss_in_batch": in_batch, "loss_alone": float(loss_alone), "spread": spread}
  land = result.landscape
  if result.best_from == "zoom" and land is not None and land["best"] is not None:
    gain = float(land["best_loss"]) - in_batch
    entry["zoom_gain"] = gain
    if not math.isfinite(loss_alone):
      rel["warnings"].append(f"the best point {result.best} failed when run on its own: its "
                             f"loss in the zoom's batch ({in_batch:.6g}) is not reproduced")
    elif 0 < gain <= spread:        # the zoom moved, by no more than round-off
      rel["warnings"].append(
          f"the zoom's gain over the landscape's best point {land['best']} ({gain:.3g}, "
          f"loss {land['best_loss']:.6g} -> {in_batch:.6g}) is within the loss's round-off "
          f"spread ({spread:.3g}: the best point scores {loss_alone:.6g} run on its own): "
          f"the landscape's best point answers as well at this resolution, and the zoom's "
          f"last moves are not a fit")
  rel["reproducibility"] = entry
  return entry


def reference(source: str, probe: str):
  """(t [s], value) of a data source: a shipped name (``SHIPPED``: the pressures in Pa,
  Zhou's level gauges in m) or a CSV with t and a probe column. A CSV's t and probe
  column must be finite (data_mod.DataError naming the file, the column and the first
  line where they are not), or the loss would be NaN after the whole fit; the shipped
  series are (tests/test_data.py). Neither need increase in time: the loss
  interpolates the run at the data's instants (``Problem.loss_of_series``), and
  digitised series (lobovsky-S1, the De Courcy one) step back here and there."""
  if source in SHIPPED:
    s = data_mod.load(source)
  else:
    s = data_mod.load_csv(source, probe, finite=True)
  return s.t, s.value


# the shipped series calibrate takes by name: P, and Zhou's gauges 0.495 m (H1) and
# 0.992 m (H2, the scenes' S1) from the impact wall
SHIPPED = ("zhou-P", "buchner-P1", "zhou-H1", "zhou-H2")


def reference_unit(source: str) -> str | None:
  """The unit of a shipped series (Pa or m); None for a CSV, whose column carries no
  unit (it is taken to be the probe's)."""
  return data_mod.load(source).unit if source in SHIPPED else None


if __name__ == "__main__":        # the command line lives in cli.py with the others
  from sph2p_jax import cli
  sys.exit(cli.calibrate_main())
