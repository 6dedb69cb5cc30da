"""The Python driver: runs compiled chunks to t_end, records probes, guards the run.

``simulate`` advances a state through the output instants every, 2 every, ... t_end.
Each instant is reached by calls of one compiled ``lax.scan`` chunk (integrator.py);
after every chunk the neighbour list is checked for overflow (then reallocated outside
jit with more room and the chunk redone from its start) and the health record is read
(a failure raises ``SimulationUnstable`` with a diagnostic). What to record is an
argument: ``probes`` maps names to jittable functions of the state, evaluated at each
instant, and ``on_output(t, state, values)`` is called after each, on the host.

To continue a run exactly (checkpoint.py), ``simulate`` takes the neighbour list and
health record the run had at its last output instant (``nbrs=``, ``health=``); while it
runs, ``runner.nbrs`` and ``runner.health`` hold those of the instant just reached, so
that ``on_output`` can save them.
"""
from __future__ import annotations

import dataclasses
import math
import time as _time
from typing import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from sph2p_jax.numerics import compiler, health as health_mod
from sph2p_jax.numerics import neighbours
from sph2p_jax.numerics.integrator import make_chunk
from sph2p_jax.physics.params import Physics
from sph2p_jax.physics.state import EXCLUDED, ParticleState

MAX_REALLOCATIONS = 8
REFIT_ROWS_ABOVE = 1.3   # a dense list's rows this many times a fresh list's are refitted


@dataclasses.dataclass
class Stats:
  """Counters of a run (host side). Times in seconds."""
  steps: int = 0
  chunks: int = 0
  reallocations: int = 0
  rebuilds: int = 0        # neighbour-list rebuilds (jax-md's skin test) in the steps
  confined: int = 0        # particle-steps bounded by walls.confine (health.Health)
  compile_s: float = 0.0
  run_s: float = 0.0
  reallocation_s: float = 0.0   # lists outgrown: chunks that overflowed and were redone,
                                # and the host allocations of the lists that replaced them
  pairs: int = 0
  neighbour_method: str = ""

  def particle_steps_per_s(self, n: int) -> float:
    return n * self.steps / self.run_s if self.run_s > 0 else 0.0


@dataclasses.dataclass
class Solution:
  """Result of ``simulate``: final state, instants [T] s, probe series name -> [T]."""
  state: ParticleState
  times: np.ndarray
  probes: dict
  stats: Stats
  health: health_mod.Health


class Runner:
  """Compiled chunks for one scene, cached by neighbour capacity (host-side helper).

  ``physics`` is the default of ``run_chunk`` and ``advance_to``; the compiled chunk takes
  the physics as an argument, so one runner serves runs of the same scene with other
  coefficients (the static fields of Physics are part of the cache key).
  """

  def __init__(self, physics: Physics, search: neighbours.NeighbourSearch,
               limits: health_mod.Limits, chunk: int = 64):
    self.physics, self.search, self.limits, self.length = physics, search, limits, chunk
    self._compiled = {}
    self._cell_list_fns = {}   # list structure (without its cell-list closures) -> closures
    self.stats = Stats(neighbour_method=search.method)
    self.nbrs = None      # the list and health record at the last output instant
    self.health = None

  def compiled(self, state, nbrs, hl, physics: Physics | None = None):
    """chunk(state, nbrs, hl) with ``physics`` (default: the runner's), compiled on first
    use for arguments of this structure, shapes and dtypes (the compile time is added to
    stats.compile_s)."""
    physics = self.physics if physics is None else physics
    # the list's static fields (its cell-list function) are part of the compiled
    # signature: a reallocated list of the same capacity still needs its own executable
    key = compiler.signature((state, nbrs, hl, physics))
    if key not in self._compiled:
      t0 = _time.perf_counter()
      fn = make_chunk(self.search, self.length, self.limits)
      self._compiled[key] = fn.lower(state, nbrs, hl, physics).compile()  # compiler.jit's options
      self.stats.compile_s += _time.perf_counter() - t0
    executable = self._compiled[key]
    return lambda st, nb, h: executable(st, nb, h, physics)

  def allocate(self, state, extra: float = 1.0):
    """A list for ``state`` with ``extra`` times a plain allocation's room
    (NeighbourSearch.allocate_grown), its cell-list closures shared (below)."""
    neighbours.check_rows(self.search, state.kind)
    nbrs = self.search.allocate_grown(state.position, extra)
    if neighbours.overflowed(nbrs):
      raise neighbours.NeighbourOverflow("neighbour allocation overflowed at once")
    # jax-md gives every allocation new (equivalent) cell-list closures, and they are
    # part of the list's pytree structure: a list with the closures of the first list of
    # its structure matches the chunk compiled for that one (a later simulate call reuses it)
    if getattr(nbrs, "cell_list_fn", None) is not None:
      key = jax.tree_util.tree_structure(dataclasses.replace(nbrs, cell_list_fn=None))
      fns = self._cell_list_fns.setdefault(key, nbrs.cell_list_fn)
      nbrs = dataclasses.replace(nbrs, cell_list_fn=fns)
    if self.limits.exclude:     # the list the steps carry holds the exclusion's mask
      nbrs = dataclasses.replace(nbrs, idx=neighbours.without_excluded(
          nbrs.idx, state.kind, self.search.format))
    return nbrs

  def fit_rows(self, state, nbrs):
    """``nbrs``, or a list allocated afresh for ``state`` where ``nbrs`` is dense and
    its rows are more than REFIT_ROWS_ABOVE times what a fresh list would hold
    (capacity_multiplier times the fullest row it lists, rounded up to the search's
    row_multiple). An overflow widens the rows to
    what the flow needed at that moment (``run_chunk``), and nothing else narrows them:
    a compressed air pocket that has relaxed (a soft air, docs/performance.md) would
    leave every row twice as wide as it needs for the rest of the run. Host side;
    counted in stats.reallocations. The chunk for the new width compiles once (the
    runner keeps every width's)."""
    if self.search.format != "dense":
      return nbrs
    n = nbrs.idx.shape[0]
    fullest = int(jnp.max(jnp.sum(nbrs.idx < n, axis=1)))
    fresh = math.ceil(max(fullest, 1) * self.search.capacity_multiplier)
    m = self.search.row_multiple          # a fresh list's rows are a multiple of this wide
    fresh = -(-fresh // m) * m
    if nbrs.idx.shape[1] <= REFIT_ROWS_ABOVE * fresh:
      return nbrs
    self.stats.reallocations += 1
    t0 = _time.perf_counter()
    nbrs = self.allocate(state)
    self.stats.reallocation_s += _time.perf_counter() - t0
    return nbrs

  def run_chunk(self, state, nbrs, hl, physics: Physics | None = None):
    """One chunk of steps (with ``physics``, default the runner's), redone from the same
    state while its list overflows (``retry``, at most MAX_REALLOCATIONS times; the
    driver and the benchmarks use it): first on a list allocated afresh for that state
    (capacity_multiplier times its fullest row or its pairs: rows no longer than the
    flow needs), then on lists 1.5x, 2.25x, ... as large.

    Returns (state, nbrs, hl, run_s, lost_s): run_s the time of the chunk kept, lost_s
    that of the overflowed chunks and the reallocations (their compiles are in
    stats.compile_s); stats.reallocations counts them."""
    lost = 0.0

    def attempt(i):
      nonlocal nbrs, lost
      fn = self.compiled(state, nbrs, hl, physics)
      t0 = _time.perf_counter()
      new_state, new_nbrs, new_hl = fn(state, nbrs, hl)
      jax.block_until_ready(new_state.time)
      elapsed = _time.perf_counter() - t0
      if not neighbours.overflowed(new_nbrs):
        return (new_state, new_nbrs, new_hl, elapsed, lost), None
      self.stats.reallocations += 1
      t1 = _time.perf_counter()
      nbrs = self.allocate(state, extra=1.5 ** i)
      lost += elapsed + (_time.perf_counter() - t1)
      return None, "the neighbour list overflowed"

    return retry(attempt, error=neighbours.NeighbourOverflow)

  def advance_to(self, state, nbrs, hl, t_target, physics: Physics | None = None):
    """Runs chunks (with ``physics``, default the runner's) until state.time reaches
    t_target; returns (state, nbrs, hl)."""
    hl = hl.replace(t_target=jnp.asarray(t_target, hl.t_target.dtype))
    target = float(hl.t_target)
    while float(state.time) < target and int(hl.cause) == 0:
      step0, rebuilds0, confined0 = int(state.step), int(hl.rebuilds), int(hl.confined)
      state, nbrs, hl, elapsed, lost = self.run_chunk(state, nbrs, hl, physics)
      self.stats.run_s += elapsed
      self.stats.reallocation_s += lost
      self.stats.steps += int(state.step) - step0
      self.stats.rebuilds += int(hl.rebuilds) - rebuilds0
      self.stats.confined += int(hl.confined) - confined0
      self.stats.chunks += 1
    return state, nbrs, hl


def retry(attempt: Callable, limit: int = MAX_REALLOCATIONS, error=RuntimeError):
  """The package's one retry loop: ``attempt(i)`` for i = 0, 1, ... returns (result,
  None) when its result stands, or (None, reason) after it has resized what the next
  try needs (a larger neighbour list, more steps an instant); at most ``limit`` retries,
  then ``error`` naming the last reason. Used by Runner.run_chunk (a chunk whose list
  overflowed) and calibrate.Problem (a rollout whose list overflowed or ran short of
  steps)."""
  reason = None
  for i in range(limit + 1):
    result, reason = attempt(i)
    if reason is None:
      return result
  raise error(f"{reason} still after {limit} retries, each larger")


def diagnostic(state, hl, limits, physics) -> dict:
  cause = int(hl.cause)
  ids, count = health_mod.offending_particles(state, limits, physics)
  if cause & health_mod.EXCLUDED_MAX and not ids:       # the excluded ones, then
    ids = np.flatnonzero(np.asarray(state.kind) == EXCLUDED)[:10].tolist()
  return failure(float(hl.bad_time), int(hl.bad_step), cause, ids, physics, limits, count)


def failure(time: float, step: int, cause: int, particles: list, physics,
            limits: health_mod.Limits | None = None,
            failing_count: int | None = None) -> dict:
  """The diagnostic of a failed run (health.SimulationUnstable's): time, step (-1 where
  not known), the cause's bits and words, the first failing particles, and the advice
  of the measured limits the run passed (health.advice; with limits and failing_count,
  how many particles failed, its advice on excluding them)."""
  return {"time": time, "step": step, "cause_bits": cause,
          "cause": health_mod.describe(cause), "particles": particles,
          "advice": health_mod.advice(cause, physics, limits, failing_count)}


_failing = compiler.jit(health_mod.failing, static_argnums=(1,))

START_ADVICE = ("the state the run starts from fails this check before its first step: "
                "the scene, the state given or the health limits put these particles "
                "there (a water or air box outside the tank, a density outside its "
                "phase's band, health.water_band or health.air_band, a non-finite "
                "value); fix the input")


def checked_start(state: ParticleState, limits: health_mod.Limits,
                  physics: Physics) -> ParticleState:
  """``state``, checked by the health checks before a fresh run's first step.

  A state that fails raises health.SimulationUnstable at its own time and step (0 for a
  scene's first state), with START_ADVICE first in its advice: the steps would otherwise
  hide some failures (walls.confine puts an air particle placed outside the tank back on
  its bound). With ``limits.exclude`` the failing particles (none non-finite) are
  excluded instead, as a step excludes them, and the first step's check counts them
  against ``exclude_max``."""
  bits = np.asarray(_failing(state, limits, physics))
  if not bits.any():
    return state
  nonfinite = bool(np.any(bits & health_mod.NONFINITE))
  if limits.exclude and not nonfinite:
    return health_mod.exclude(state, limits, physics)
  ids = np.flatnonzero(bits)
  d = failure(float(state.time), int(state.step), int(np.bitwise_or.reduce(bits)),
              ids[:10].tolist(), physics, limits, len(ids))
  d["advice"] = [START_ADVICE] + d["advice"]
  raise health_mod.SimulationUnstable(d, state)


def output_times(t_start: float, t_end: float, every: float) -> np.ndarray:
  """The instants every, 2 every, ... after t_start up to t_end (t_end included).

  t_start within 1e-4 every of an instant counts as that instant (float32 clocks), t_end
  included: a state already at t_end (float32 0.69999999 of 0.7) has no instant left.
  """
  if t_start >= t_end - reached_tolerance(every):
    return np.zeros(0)
  k0 = int(math.floor(t_start / every + 1e-4)) + 1   # a float32 clock at 0.0199999 is at 0.02
  k1 = int(math.floor(t_end / every + 1e-9))
  times = [k * every for k in range(k0, k1 + 1)]
  if not times or times[-1] < t_end - 1e-9 * max(t_end, 1.0):
    times.append(t_end)
  return np.asarray(times)


def reached_tolerance(every: float) -> float:
  """How far short of an instant a clock may read and be at it: 1e-4 of the output
  interval (a float32 clock at 0.7 reads 0.69999999, 1.2e-8 short)."""
  return 1e-4 * every


def simulate(state: ParticleState, physics: Physics, t_end: float, *,
             search: neighbours.NeighbourSearch, limits: health_mod.Limits,
             every: float, probes: Mapping[str, Callable] | None = None,
             on_output: Callable | None = None, chunk: int = 64,
             runner: Runner | None = None, nbrs=None,
             health: health_mod.Health | None = None) -> Solution:
  """Advances ``state`` to ``t_end`` [s], recording ``probes`` every ``every`` seconds.

  nbrs, health: the neighbour list and health record to start from (a resumed run:
  see checkpoint.py); by default a fresh list and record. runner: a Runner of the same
  search and limits, whose compiled chunks are reused; the run uses ``physics``, not
  the runner's own (a chunk compiles again only if its static fields differ).
  Raises health.SimulationUnstable on the first failed check; ``on_output`` has already
  been called for every instant completed before it. A fresh start (no ``health``) checks
  ``state`` itself first (``checked_start``): a state that fails before its first step is
  the input's fault, reported as such at step 0, not put back by walls.confine's bound.
  """
  runner = runner or Runner(physics, search, limits, chunk)
  if health is None:
    state = checked_start(state, limits, physics)
  probes = dict(probes or {})
  probe_fn = compiler.jit(lambda s: {k: f(s) for k, f in probes.items()})
  if nbrs is None:
    nbrs = runner.allocate(state)
  hl = health if health is not None else health_mod.initial(float(state.time),
                                                             state.density.dtype)
  runner.nbrs, runner.health = nbrs, hl
  times, series = [], {k: [] for k in probes}
  for t in output_times(float(state.time), t_end, every):
    state, nbrs, hl = runner.advance_to(state, nbrs, hl, t, physics)
    runner.nbrs, runner.health = nbrs, hl
    if int(hl.cause):
      raise health_mod.SimulationUnstable(diagnostic(state, hl, limits, physics), state)
    nbrs = runner.nbrs = runner.fit_rows(state, nbrs)
    values = {k: float(v) for k, v in probe_fn(state).items()}
    times.append(float(t))
    for k, v in values.items():
      series[k].append(v)
    if on_output is not None:
      on_output(float(t), state, values)
  runner.stats.pairs = neighbours.pair_count(nbrs)
  return Solution(state, np.asarray(times), {k: np.asarray(v) for k, v in series.items()},
                  runner.stats, hl)
