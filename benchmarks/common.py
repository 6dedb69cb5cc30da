"""Shared pieces of the benchmarks: machine facts and a timed run of a scene."""
from __future__ import annotations

import dataclasses
import datetime
import json
import os
import platform
import resource
import time

import jax
import jax.numpy as jnp
import numpy as np

from sph2p_jax import api
from sph2p_jax.numerics import driver, health, neighbours
from sph2p_jax.io import config
from sph2p_jax.physics.state import counts

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ZHOU_TWO_PHASE = os.path.join(ROOT, "configs", "zhou1999_two_phase.toml")


VECTOR_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512vl",
                "avx512_vpopcntdq", "asimd", "sve")


def vector_extensions(cpuinfo: str) -> list:
  """The vector instruction sets of VECTOR_FLAGS that /proc/cpuinfo's first "flags"
  (x86) or "Features" (Arm) line lists: what XLA's CPU code can use, and what a
  benchmark's speed on another host depends on (docs/performance.md, "The rebuild by
  blocks of a cell": the fast-math gain moved with the host)."""
  for line in cpuinfo.splitlines():
    if line.startswith(("flags", "Features")):
      have = set(line.split(":", 1)[1].split())
      return [f for f in VECTOR_FLAGS if f in have]
  return []


def machine() -> dict:
  cpu, info = platform.processor(), ""
  try:
    with open("/proc/cpuinfo") as f:
      info = f.read()
  except OSError:
    pass
  for line in info.splitlines():
    if line.startswith("model name"):
      cpu = line.split(":", 1)[1].strip()
      break
  dev = jax.devices()[0]
  return {"cpu": cpu, "cores": os.cpu_count(), "vector_extensions": vector_extensions(info),
          "device": str(dev), "device_kind": getattr(dev, "device_kind", ""),
          "jax": jax.__version__, "platform": platform.platform()}


# Peak memory bandwidth [B/s] by the device_kind jax reports (vendors' data sheets); the
# first key found in the kind counts. None for a device not listed (the CPU's depends on
# the host's memory channels: docs/performance.md measured 24 GB/s here).
PEAK_BANDWIDTH = (("H200", 4.8e12), ("H100 PCIe", 2.0e12), ("H100", 3.35e12),
                  ("A100-SXM4-80GB", 2.04e12), ("A100", 1.555e12))
SLOT_BYTES = 60      # bytes a dense pair slot gathers per pass (docs/performance.md)


def peak_bandwidth(kind: str):
  return next((bw for key, bw in PEAK_BANDWIDTH if key in kind), None)


def bandwidth_fraction(slots: int, s_per_step: float, kind: str):
  """(bytes/s, fraction or None): SLOT_BYTES x ``slots`` dense pair slots per measured
  step, and the fraction of the device's peak bandwidth that is (the time a step would
  take at the bandwidth bound of one pass that re-reads every gathered field from memory,
  over the time it took). A step makes more than one pass over its slots, so the
  fraction is a floor of what the step achieves, an estimate, not a counter reading."""
  rate = SLOT_BYTES * slots / s_per_step
  peak = peak_bandwidth(kind)
  return rate, None if peak is None else rate / peak


def peak_rss_mib() -> float:
  return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


ORDERS = ("built", "random", "cell_sorted")


def reorder(state, order: str, cell: float, seed: int = 0):
  """The state with its particles permuted: "built" (the lattice order the scene makes,
  rows of neighbours contiguous), "random" (a shuffled order: the locality a long flow
  drifts towards) or "cell_sorted" (shuffled, then sorted by cell of size ``cell``,
  row-major: what a periodic re-sort would restore)."""
  if order not in ORDERS:
    raise ValueError(f"order must be one of {ORDERS}")
  n = state.n
  if order == "built":
    return state
  perm = np.random.default_rng(seed).permutation(n)
  if order == "cell_sorted":
    x = np.asarray(state.position)[perm]
    c = np.floor((x - x.min(axis=0)) / cell).astype(np.int64)
    perm = perm[np.lexsort(tuple(c[:, i] for i in range(c.shape[1])))]
  perm = jnp.asarray(perm)
  return jax.tree.map(lambda v: v[perm] if getattr(v, "ndim", 0) and v.shape[0] == n else v,
                      state)


def timed_steps(overrides, steps: int, warm_chunks: int = 1, order: str = "built",
                fluid_rows: bool = True, fragments=()) -> dict:
  """Builds the Zhou scene with overrides, compiles, then times ``steps`` steps
  (particles in the given ``order``, see ``reorder``). run_s is the time of the steps;
  a chunk whose list overflowed is redone (driver.Runner.run_chunk), and it, the
  reallocation and the recompile are reported apart (reallocations, realloc_s). A run
  that fails a health check raises health.SimulationUnstable (its later steps are
  skipped, so their time would not be a step's).
  fluid_rows=False: the dense pair loop over every row, walls' included (the code
  before NeighbourSearch.fluid_rows), for comparison. fragments: files laid over the
  scene before the overrides (as ``run --with``)."""
  sc = api.build(config.load_scene(ZHOU_TWO_PHASE, overrides, fragments))
  search = api.make_search(sc)
  st = reorder(sc.state, order, search.cutoff + search.skin)
  if order != "built":   # the search masks boundary-boundary pairs by index: the new kinds
    search = api.make_search(dataclasses.replace(sc, state=st))
  if not fluid_rows:
    search = dataclasses.replace(search, fluid_rows=None)
  chunk = sc.spec.time.chunk
  runner = driver.Runner(sc.physics, search, sc.limits, chunk)
  nbrs = runner.allocate(st)
  hl = health.initial(1e3, st.density.dtype)   # a target far ahead: every step runs
  runner.compiled(st, nbrs, hl)
  compile_s = runner.stats.compile_s
  for _ in range(warm_chunks):
    st, nbrs, hl, _, _ = runner.run_chunk(st, nbrs, hl)
  n_chunks = max(steps // chunk, 1)
  run_s = realloc_s = 0.0
  compiled_before, reallocs_before = runner.stats.compile_s, runner.stats.reallocations
  rebuilds_before, step_before = int(hl.rebuilds), int(st.step)
  for _ in range(n_chunks):
    st, nbrs, hl, kept_s, lost_s = runner.run_chunk(st, nbrs, hl)
    # the lost chunks, the new lists and their compiles are counted apart (realloc_s):
    # a run pays them a few times, not per step
    run_s += kept_s
    realloc_s += lost_s
  realloc_s += runner.stats.compile_s - compiled_before
  reallocs = runner.stats.reallocations - reallocs_before
  if int(hl.cause):      # the steps after a failed check are skipped: no time a step
    raise health.SimulationUnstable(driver.diagnostic(st, hl, sc.limits, sc.physics))
  done = int(st.step) - step_before          # the steps taken, not the ones asked for
  n = st.n
  pairs = neighbours.pair_count(nbrs)
  return {"overrides": list(overrides), "order": order, "fluid_rows": search.fluid_rows,
          "particles": counts(st), "steps": done,
          "run_s": run_s, "compile_s": compile_s, "s_per_step": run_s / done,
          "particle_steps_per_s": n * done / run_s,
          "stored_pairs": pairs, "pair_layout": search.format,
          "pair_slots": int(np.prod(nbrs.idx.shape)),
          "dt_s": float(st.dt_prev), "healthy": int(hl.cause) == 0,
          "reallocations": reallocs, "realloc_s": realloc_s,
          "rebuilds": int(hl.rebuilds) - rebuilds_before, "peak_rss_mib": peak_rss_mib()}


def interleaved_executables(exes: dict, args, rounds: int, steps: int, first: str,
                            second: str) -> tuple:
  """Two (or more) compiled chunks of ``steps`` steps run from the same ``args``
  (state, nbrs, hl, physics), warmed once, then timed interleaved round by round.

  Returns (times {name: [s a step per round]}, comparison): the health causes of each
  end state and the largest differences of position [m] and of density over rho0
  between the end states of ``first`` and ``second`` (benchmarks.fast_math and
  benchmarks.row_groups, two compiles of one chunk)."""
  ends = {k: jax.block_until_ready(e(*args)) for k, e in exes.items()}   # warm
  times = {k: [] for k in exes}
  for _ in range(rounds):
    for k, e in exes.items():
      t0 = time.perf_counter()
      jax.block_until_ready(e(*args))
      times[k].append((time.perf_counter() - t0) / steps)
  a, b = ends[first][0], ends[second][0]
  rho0 = float(args[3].rho0_water)
  return times, {
      "health_causes": {k: int(v[2].cause) for k, v in ends.items()},
      "max_position_diff_m": float(np.max(np.abs(np.asarray(a.position)
                                                 - np.asarray(b.position)))),
      "max_density_diff_rel": float(np.max(np.abs(np.asarray(a.density)
                                                  - np.asarray(b.density))) / rho0)}


def write_result(suite: str, payload: dict) -> str:
  out = os.path.join(ROOT, "benchmarks", "results")
  os.makedirs(out, exist_ok=True)
  tag = "cpu" if "cpu" in payload["machine"]["device"].lower() else "gpu"
  date = datetime.date.today().isoformat()
  path = os.path.join(out, f"{suite}-{tag}{payload['machine']['cores']}-{date}.json")
  merged = {}
  if os.path.exists(path):   # a partial rerun (--only) replaces its sections, keeps the rest
    try:
      with open(path) as f:
        merged = json.load(f)
    except (OSError, ValueError):
      merged = {}
  when = dict(merged.get("measured_at") or {
      k: merged.get("started") for k in merged if k not in ("suite", "machine", "started")})
  for key in payload:
    if key not in ("suite", "machine", "started", "measured_at"):
      when[key] = payload.get("started")
  merged.update(payload)
  merged["measured_at"] = when
  tmp = path + ".tmp"
  with open(tmp, "w") as f:
    json.dump(merged, f, indent=1, default=float)
  os.replace(tmp, path)
  return path
