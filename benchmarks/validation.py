"""The Zhou resolution study: RMSE of p* at P against dp, single- and two-phase.

    python -m benchmarks.validation --run         # runs the study into runs/validation/
    python -m benchmarks.validation DIR [DIR ...]  # reads run directories made before
    python -m benchmarks.validation DIR --with-records RESULT.json
        # adds the records of an earlier result for the (dp, scene) pairs DIR does not run

Every run is the shipped scene (configs/zhou1999_{single,two}_phase.toml) at one dp with
nothing else changed, so the figure shows the defaults. Writes
benchmarks/results/validation-<machine>-<date>.json (sph2p_jax.measure.metrics.run_metrics of
each run) and docs/figures/rmse_vs_dp.png. The two-phase dp = 0.01 run takes about an
hour on a 2-core CPU.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from benchmarks.common import machine, write_result  # noqa: E402
from sph2p_jax.measure import metrics  # noqa: E402

DPS = (0.04, 0.03, 0.02, 0.01)
SCENES = {False: "configs/zhou1999_single_phase.toml", True: "configs/zhou1999_two_phase.toml"}


def run_study(out_root: str, dps=DPS) -> list[str]:
  """Runs each scene at each dp (the cheapest first) and returns the run directories."""
  dirs = []
  for dp in sorted(dps, reverse=True):
    for air in (False, True):
      d = os.path.join(out_root, f"{'two' if air else 'single'}_dp{dp}")
      rc = subprocess.run([sys.executable, "-m", "sph2p_jax", "run", SCENES[air], "--out",
                           d, "--force", "--no-progress", "--set", f"scene.dp={dp}"],
                          cwd=ROOT).returncode
      if rc not in (0, 3):      # 3: unstable, a result too (its summary says so)
        raise RuntimeError(f"the run of {d} ended with exit code {rc}")
      dirs.append(d)
  return dirs


def figure(records: list, path: str) -> None:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  fig, axes = plt.subplots(1, 3, figsize=(15, 4))
  value = {
      "rmse_p_star_2.2_7": lambda r: r.get("pressure", {}).get("rmse_p_star_2.2_7"),
      "rmse_p_star_2.2_5.5": lambda r: r.get("pressure", {}).get("rmse_p_star_2.2_5.5"),
      "vs_sph": lambda r: r.get("vs_sph_H400", {}).get("trixi-H400-P160")}
  for air, marker in ((False, "s-"), (True, "o-")):
    rs = sorted((r for r in records if r["air"] == air), key=lambda r: r["dp"])
    for ax, key in zip(axes, value):
      pts = [(r["dp"], value[key](r)) for r in rs if value[key](r) is not None]
      if pts:
        ax.plot(*zip(*pts), marker, label="two-phase" if air else "single-phase")
  labels = ("RMSE of p* at P against Buchner P1, t* in [2.2, 7]",
            "the same, t* in [2.2, 5.5]",
            "RMSE of p* at P against the H/400 WCSPH solution, [2.2, 7]")
  for ax, key, label in zip(axes, value, labels):
    if key != "vs_sph":
      ax.axhline(0.107 if key == "rmse_p_star_2.2_7" else 0.046, color="k", lw=0.8,
                 ls="--", label="Marrone et al. 2011, delta-SPH (as ANCHORS.md lists it)")
    ax.set_xscale("log")
    ax.invert_xaxis()
    ax.set_xlabel("dp [m]")
    ax.set_ylabel(label, fontsize=8)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
  fig.suptitle("Zhou dam break at P: against Buchner P1 and against a converged (H/400) "
               "single-phase WCSPH solution; shipped defaults")
  fig.tight_layout()
  fig.savefig(path, dpi=110)
  plt.close(fig)


def main(argv=None) -> int:
  ap = argparse.ArgumentParser()
  ap.add_argument("dirs", nargs="*", help="run directories of the study")
  ap.add_argument("--run", action="store_true", help="run the study into runs/validation")
  ap.add_argument("--with-records", metavar="JSON",
                  help="an earlier result of this benchmark: its records for the (dp, "
                       "scene) pairs not among the run directories are kept (each "
                       "marked with the file it came from)")
  args = ap.parse_args(argv)
  dirs = list(args.dirs)
  if args.run:
    dirs += run_study(os.path.join(ROOT, "runs", "validation"))
  if not dirs:
    ap.error("give run directories or --run")
  records = [metrics.run_metrics(d) for d in dirs]
  if args.with_records:
    import json
    with open(args.with_records) as f:
      earlier = json.load(f)["records"]
    have = {(r["dp"], r["air"]) for r in records}
    records += [{**r, "from": os.path.relpath(args.with_records, ROOT)} for r in earlier
                if (r["dp"], r["air"]) not in have]
  path = write_result("validation", {"machine": machine(), "records": records})
  figure(records, os.path.join(ROOT, "docs", "figures", "rmse_vs_dp.png"))
  print(f"wrote {path} and docs/figures/rmse_vs_dp.png")
  return 0


if __name__ == "__main__":
  sys.exit(main())
