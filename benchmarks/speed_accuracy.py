"""Speed against accuracy from finished Zhou runs: what each run cost against how near P
came to the experiment and to the converged simulation.

    python -m benchmarks.speed_accuracy [--cost wall] LABEL=RUN_DIR [LABEL=RUN_DIR ...]

Every run is read from its directory (summary.json for the cost, probes.csv through
``metrics.run_metrics`` for the accuracy), so runs made on a loaded machine still
compare: the cost axis is particle-steps per simulated second (particles x steps /
simulated time), which does not depend on what else ran; the wall seconds per simulated
second are recorded beside it. ``--cost wall`` draws the wall seconds instead: the axis
for schemes whose steps cost differently (time.scheme = "kick_drift" takes half the steps
at about 1.5x each), valid for runs of one sitting on an unloaded machine. Runs with one
LABEL are one line (ordered by dp). Writes
benchmarks/results/speed_accuracy-<machine>-<date>.json and a PNG beside it (RMSE of p*
at P over t* in [2.2, 5.5] against Buchner P1, and over [2.2, 7] against the H/400
simulation, both against the cost). docs/performance.md reads them.
"""
from __future__ import annotations

import argparse
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from benchmarks.common import machine, write_result  # noqa: E402
from sph2p_jax.measure import metrics  # noqa: E402


def record(label: str, run_dir: str) -> dict:
  """One point: the run's cost and accuracy (ValueError for an unfinished run)."""
  with open(os.path.join(run_dir, "summary.json")) as f:
    s = json.load(f)
  if s.get("status") != "completed":
    raise ValueError(f"{run_dir}: the run did not complete ({s.get('status')})")
  m = metrics.run_metrics(run_dir)
  t = s["t_end_s"]
  return {"label": label, "run": os.path.abspath(run_dir), "dp": m["dp"],
          "particles": s["particles"]["total"], "steps": s["steps"],
          "particle_steps_per_sim_s": s["particles"]["total"] * s["steps"] / t,
          "wall_s_per_sim_s": s["wall_s"] / t,
          "rmse_p_star_2.2_5.5": m["pressure"].get("rmse_p_star_2.2_5.5"),
          "rmse_p_star_2.2_7": m["pressure"].get("rmse_p_star_2.2_7"),
          "vs_sph_H400_P": m.get("vs_sph_H400", {}).get("trixi-H400-P160")}


COSTS = {"particle_steps": ("particle_steps_per_sim_s",
                             "cost: particle-steps per simulated second"),
         "wall": ("wall_s_per_sim_s", "cost: wall seconds per simulated second (one sitting)")}


def figure(records: list, path: str, cost: str = "particle_steps") -> None:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  fig, axes = plt.subplots(1, 2, figsize=(11, 4))
  keys = (("rmse_p_star_2.2_5.5", "RMSE of p* at P against Buchner P1, t* in [2.2, 5.5]"),
          ("vs_sph_H400_P", "RMSE of p* at P against the H/400 simulation, [2.2, 7]"))
  for label in dict.fromkeys(r["label"] for r in records):
    rs = sorted((r for r in records if r["label"] == label), key=lambda r: -r["dp"])
    for ax, (key, _) in zip(axes, keys):
      pts = [(r[COSTS[cost][0]], r[key], r["dp"]) for r in rs
             if r[key] is not None]
      if not pts:
        continue
      line, = ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=label)
      for x, y, dp in pts:
        ax.annotate(f"{dp:g}", (x, y), textcoords="offset points", xytext=(4, 4),
                    fontsize=7, color=line.get_color())
  for ax, (_, name) in zip(axes, keys):
    ax.set_xscale("log")
    ax.set_xlabel(COSTS[cost][1])
    ax.set_ylabel(name, fontsize=8)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
  fig.suptitle("Zhou dam break, 1.75 s: cost against accuracy at P (points labelled by dp)",
               fontsize=10)
  fig.tight_layout()
  fig.savefig(path, dpi=110)
  plt.close(fig)


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--cost", choices=tuple(COSTS), default="particle_steps",
                  help="the figure's cost axis (the JSON holds both)")
  ap.add_argument("runs", nargs="+", metavar="LABEL=RUN_DIR")
  args = ap.parse_args(argv)
  records = []
  for item in args.runs:
    label, sep, run_dir = item.rpartition("=")      # a label may hold "=", a path not
    if not sep or not label or not run_dir:
      ap.error(f"{item!r}: give LABEL=RUN_DIR")
    if not os.path.isfile(os.path.join(run_dir, "summary.json")):
      ap.error(f"{item!r}: {run_dir} holds no summary.json (not a finished run "
               "directory of python -m sph2p_jax run)")
    try:
      records.append(record(label, run_dir))
    except ValueError as err:
      ap.error(str(err))
  path = write_result("speed_accuracy", {"machine": machine(), "records": records})
  figure(records, path.replace(".json", ".png"), args.cost)
  print(path)
  for r in records:
    print(f"{r['label']:>28} dp {r['dp']:<5g} {r['particle_steps_per_sim_s'] / 1e6:8.1f} M "
          f"particle-steps/sim s, {r['wall_s_per_sim_s']:7.1f} wall s/sim s, RMSE [2.2, 5.5] "
          f"{r['rmse_p_star_2.2_5.5']}, vs H/400 {r['vs_sph_H400_P']}")
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
