"""Shared pieces of the benchmarks: machine facts and a timed run of a scene."""
from __future__ import annotations

import datetime
import json
import os
import platform
import resource
import time

import jax
import numpy as np

from sph2p_jax import api, config, driver, health, neighbours
from sph2p_jax.state import counts

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ZHOU_TWO_PHASE = os.path.join(ROOT, "configs", "zhou1999_two_phase.toml")


def machine() -> dict:
  cpu = platform.processor()
  try:
    with open("/proc/cpuinfo") as f:
      for line in f:
        if line.startswith("model name"):
          cpu = line.split(":", 1)[1].strip()
          break
  except OSError:
    pass
  return {"cpu": cpu, "cores": os.cpu_count(), "device": str(jax.devices()[0]),
          "jax": jax.__version__, "platform": platform.platform()}


def peak_rss_mib() -> float:
  return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def timed_steps(overrides, steps: int, warm_chunks: int = 1) -> dict:
  """Builds the Zhou scene with overrides, compiles, then times ``steps`` steps."""
  cfg = config.load_scene(ZHOU_TWO_PHASE, overrides)
  sc = api.build(cfg)
  search = api.make_search(sc)
  chunk = cfg["time"]["chunk"]
  runner = driver.Runner(sc.physics, search, sc.limits, chunk)
  st = sc.state
  nbrs = runner.allocate(st)
  hl = health.initial(1e3, st.density.dtype)   # a target far ahead: every step runs
  fn = runner._get(st, nbrs, hl)
  compile_s = runner.stats.compile_s
  for _ in range(warm_chunks):
    st, nbrs, hl = fn(st, nbrs, hl)
  jax.block_until_ready(st.time)
  n_chunks = max(steps // chunk, 1)
  t0 = time.perf_counter()
  reallocs = 0
  for _ in range(n_chunks):
    st2, nbrs2, hl2 = fn(st, nbrs, hl)
    jax.block_until_ready(st2.time)
    if neighbours.overflowed(nbrs2):
      reallocs += 1
      nbrs = runner.allocate(st, extra=1.5)
      fn = runner._get(st, nbrs, hl)
      continue
    st, nbrs, hl = st2, nbrs2, hl2
  run_s = time.perf_counter() - t0
  done = n_chunks * chunk
  n = st.n
  pairs = neighbours.pair_count(nbrs)
  return {"overrides": list(overrides), "particles": counts(st), "steps": done,
          "run_s": run_s, "compile_s": compile_s, "s_per_step": run_s / done,
          "particle_steps_per_s": n * done / run_s,
          "stored_pairs": pairs, "pair_layout": search.format,
          "dt_s": float(st.dt_prev), "healthy": int(hl.cause) == 0,
          "reallocations": reallocs, "peak_rss_mib": peak_rss_mib()}


def write_result(suite: str, payload: dict) -> str:
  out = os.path.join(ROOT, "benchmarks", "results")
  os.makedirs(out, exist_ok=True)
  tag = "cpu" if "cpu" in payload["machine"]["device"].lower() else "gpu"
  date = datetime.date.today().isoformat()
  path = os.path.join(out, f"{suite}-{tag}{payload['machine']['cores']}-{date}.json")
  with open(path, "w") as f:
    json.dump(payload, f, indent=1, default=float)
  return path
