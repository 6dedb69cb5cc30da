"""The neighbour rows' margin (numerics.capacity_multiplier) in whole runs.

    python -m benchmarks.capacity --run OUT_DIR [--dp 0.04] [--multipliers 1.3,1.1,1.0]
    python -m benchmarks.capacity RUN_DIR [RUN_DIR ...]      # collect runs made before

`--run` makes the whole runs (`python -m sph2p_jax run` of the two-phase and the
single-phase Zhou scene for each multiplier, in turn), then collects them; a run
directory given on its own is collected as it is. Collected per run, from its
summary.json, config.toml and checkpoint.h5: the multiplier, particles, steps, run
time, ms per step, reallocations, the dense row width the run ended with, and the RMSE
of p* at P over t* in [2.2, 7]. Writes benchmarks/results/capacity-<machine>-<date>.json
and a PNG beside it (ms per step against the multiplier, one line per scene).
docs/performance.md, "Rows and particle order in the flow", reads them.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import h5py

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from benchmarks.common import ROOT, machine, write_result  # noqa: E402
from sph2p_jax.io import config, spec as spec_mod  # noqa: E402

SCENES = {"two_phase": "zhou1999_two_phase.toml", "single_phase": "zhou1999_single_phase.toml"}


def collect(run_dir: str) -> dict:
  """One record of a finished run directory (ValueError naming what is missing)."""
  try:
    with open(os.path.join(run_dir, "summary.json")) as f:
      s = json.load(f)
    spec = spec_mod.load_stored(os.path.join(run_dir, "config.toml"))
    with h5py.File(os.path.join(run_dir, "checkpoint.h5"), "r") as f:
      width = int(f["neighbours/idx"].shape[-1])
  except (OSError, KeyError, config.ConfigError) as err:
    raise ValueError(f"{run_dir}: not a finished run directory ({err})") from None
  if s.get("status") != "completed":
    raise ValueError(f"{run_dir}: the run did not complete ({s.get('status')})")
  return {"run": os.path.abspath(run_dir),
          "scene": "two_phase" if spec.scene.air else "single_phase",
          "dp": spec.scene.dp, "capacity_multiplier": spec.numerics.capacity_multiplier,
          "neighbour_format": spec.numerics.neighbour_format,
          "particles": s["particles"]["total"], "steps": s["steps"], "run_s": s["run_s"],
          "wall_s": s["wall_s"], "compile_s": s["compile_s"],
          "ms_per_step": 1e3 * s["run_s"] / s["steps"],
          "reallocations": s["neighbour_reallocations"], "row_width_at_end": width,
          "rmse_p_star_2.2_7": s["zhou"]["pressure"]["rmse_p_star_2.2_7"]}


def run_sweep(out: str, dp: float, multipliers) -> list:
  dirs = []
  for name, scene in SCENES.items():
    for m in multipliers:
      d = os.path.join(out, f"{name}-dp{dp}-m{m}")
      subprocess.run([sys.executable, "-m", "sph2p_jax", "run",
                      os.path.join(ROOT, "configs", scene), "--out", d, "--no-progress",
                      "--set", f"scene.dp={dp}", "--set", f"numerics.capacity_multiplier={m}"],
                     check=True, cwd=ROOT)
      dirs.append(d)
  return dirs


def figure(records, path):
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  fig, ax = plt.subplots(figsize=(6, 3.6))
  for scene in sorted({r["scene"] for r in records}):
    rs = sorted((r for r in records if r["scene"] == scene), key=lambda r: r["capacity_multiplier"])
    dp = rs[0]["dp"]
    ax.plot([r["capacity_multiplier"] for r in rs], [r["ms_per_step"] for r in rs], "o",
            label=f"{scene.replace('_', '-')}, dp {dp:g}")
    for r in {r["capacity_multiplier"]: r for r in rs}.values():   # one label a setting
      ax.annotate(f"K {r['row_width_at_end']}", (r["capacity_multiplier"], r["ms_per_step"]),
                  fontsize=7, xytext=(4, 2), textcoords="offset points")
  ax.set_xlabel("numerics.capacity_multiplier"); ax.set_ylabel("ms per step, whole run")
  ax.set_title("dense rows' margin: cost of a step (K = row width at the end)", fontsize=9)
  ax.grid(alpha=0.3); ax.legend(fontsize=8)
  fig.tight_layout(); fig.savefig(path, dpi=110); plt.close(fig)


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(prog="python -m benchmarks.capacity", description=__doc__.split("\n")[0])
  ap.add_argument("runs", nargs="*", help="finished run directories to collect")
  ap.add_argument("--run", metavar="OUT_DIR", help="make the sweep's runs in OUT_DIR first")
  ap.add_argument("--dp", type=float, default=0.04)
  ap.add_argument("--multipliers", default="1.3,1.1,1.0")
  a = ap.parse_args(argv)
  dirs = list(a.runs)
  if a.run:
    try:
      multipliers = [float(m) for m in a.multipliers.split(",")]
    except ValueError:
      ap.error(f"--multipliers takes numbers separated by commas, got {a.multipliers!r}")
    dirs += run_sweep(a.run, a.dp, multipliers)
  if not dirs:
    ap.error("give run directories or --run OUT_DIR")
  try:
    records = [collect(d) for d in dirs]
  except ValueError as err:
    print(f"error: {err}", file=sys.stderr)
    return 2
  for r in records:
    print(f"{r['scene']:12s} dp {r['dp']:g} x{r['capacity_multiplier']:g}: {r['ms_per_step']:.3f} ms/step, "
          f"K {r['row_width_at_end']}, {r['reallocations']} reallocations, RMSE {r['rmse_p_star_2.2_7']:.3f}")
  path = write_result("capacity", {"machine": machine(), "capacity": records})
  figure(records, path.replace(".json", ".png"))
  print(f"wrote {path}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
