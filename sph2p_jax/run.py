"""One run of a scene to its directory: the work behind `python -m sph2p_jax run`."""
from __future__ import annotations

import csv
import os
import sys
import time

import numpy as np

from sph2p_jax import api, config as config_mod, health, metrics, output, probes
from sph2p_jax import driver as simulate_mod
from sph2p_jax.state import counts


class RunDirExists(FileExistsError):
  pass


def zhou_gauges(cfg: dict) -> tuple[str | None, dict]:
  """Which probes compare with which Zhou data set (by position), for a Zhou-like tank."""
  tank = cfg["scene"]["tank"]
  if abs(tank[0] - 3.22) > 1e-6:
    return None, {}
  pressure = next((p["name"] for p in cfg["probes"]["pressure"]
                   if abs(p["point"][0] - tank[0]) < 1e-6 and abs(p["point"][-1] - 0.16) < 1e-3),
                  None)
  gauges = {}
  for p in cfg["probes"]["level"]:
    for ds, dist in (("zhou-H1", 0.495), ("zhou-H2", 0.992)):
      if abs(tank[0] - p["x"] - dist) < 1e-3:
        gauges[p["name"]] = ds
  return pressure, gauges


def prepare_dir(out_dir: str, force: bool) -> None:
  if os.path.exists(out_dir) and os.listdir(out_dir) and not force:
    raise RunDirExists(f"{out_dir} already holds a run; choose another --out or add --force")
  os.makedirs(out_dir, exist_ok=True)


def run(cfg: dict, out_dir: str, *, progress: bool = True, force: bool = False) -> dict:
  """Runs a validated scene, writing every output into out_dir; returns the summary.

  Raises health.SimulationUnstable (after writing the summary) or KeyboardInterrupt
  (after closing the files); nothing completed before either is lost.
  """
  prepare_dir(out_dir, force)
  t_wall = time.perf_counter()
  scene = api.build(cfg)
  search = api.make_search(scene)
  probe_fns = probes.from_config(cfg, scene.physics)
  writer = output.RunWriter(out_dir, probe_fns, config_mod.to_toml(cfg), scene.state.dim)
  out = cfg["output"]
  t_end = cfg["time"]["t_end"]
  every_snap = max(int(round(out["snapshot_every"] / out["every"])), 1)
  runner = simulate_mod.Runner(scene.physics, search, scene.limits, cfg["time"]["chunk"])
  n = scene.state.n
  bar = _progress(t_end, progress)
  k = {"i": 0}

  def on_output(t, state, values):
    writer.probe_row(t, values)
    k["i"] += 1
    if out["snapshots"] and (k["i"] % every_snap == 0 or t >= t_end - 1e-12):
      writer.snapshot(t, int(state.step), output.snapshot_arrays(state, scene.physics))
    if bar is not None:
      rate = runner.stats.steps / runner.stats.run_s if runner.stats.run_s else 0.0
      bar.n = round(t, 6)
      bar.set_postfix_str(f"{rate:,.0f} steps/s, {rate * n / 1e6:.2f} M particle-steps/s")
      bar.refresh()

  summary = {"status": "running", "particles": counts(scene.state),
             "neighbour_method": search.method, "dt_first_s": None}
  if out["snapshots"]:
    writer.snapshot(0.0, 0, output.snapshot_arrays(scene.state, scene.physics))
  sol = None
  try:
    sol = api.simulate(scene, t_end, probes=probe_fns, on_output=on_output, runner=runner)
    summary["status"] = "completed"
  except health.SimulationUnstable as err:
    summary["status"] = "unstable"
    summary["diagnostic"] = err.diagnostic
    raise
  except KeyboardInterrupt:
    summary["status"] = "interrupted"
    raise
  finally:
    if bar is not None:
      bar.close()
    writer.close()
    st = runner.stats
    summary.update({
        "t_end_s": t_end, "steps": st.steps, "chunks": st.chunks,
        "neighbour_reallocations": st.reallocations, "compile_s": st.compile_s,
        "run_s": st.run_s, "wall_s": time.perf_counter() - t_wall,
        "particle_steps_per_s": st.particle_steps_per_s(n)})
    pname, gauges = zhou_gauges(cfg)
    times, series = _read_probes(os.path.join(out_dir, "probes.csv"))
    if len(times) >= 2 and (pname or gauges):
      summary["zhou"] = metrics.zhou_metrics(times, series, pname, gauges)
    output.write_summary(out_dir, summary)
  return summary


def _read_probes(path: str):
  """probes.csv back as (t [T], name -> [T]); empty if it cannot be read."""
  try:
    with open(path, newline="") as f:
      rows = list(csv.reader(f))
  except OSError:
    return np.zeros(0), {}
  if len(rows) < 2:
    return np.zeros(0), {}
  values = np.asarray([[float(v) for v in r] for r in rows[1:]], float)
  return values[:, 0], {name: values[:, i] for i, name in enumerate(rows[0]) if i > 0}


def _progress(t_end: float, enabled: bool):
  if not enabled:
    return None
  try:
    from tqdm import tqdm
  except ImportError:
    return None
  return tqdm(total=t_end, unit="s sim", bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s "
              "[{elapsed}<{remaining}{postfix}]", file=sys.stderr, dynamic_ncols=True)
