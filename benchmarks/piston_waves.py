"""The piston wavemaker's waves against linear wavemaker theory (docs/validation.md, "A
piston's waves").

    python -m benchmarks.piston_waves DIR [DIR ...] [--figure FILE]

Each DIR is a finished run of configs/piston_waves.toml (any dp, any stroke): its
config.toml gives the paddle's stroke 2 A, its period and the still depth, its
probes.csv the level gauges. For each gauge the wave height is read over whole periods
(metrics.wave_height) from 2 periods after the theory's wave front (the group velocity)
reaches it until the long wave of the paddle's impulsive start comes back from the far
wall (at sqrt(g d)) or t_end; it prints
one Markdown row a run (the theory's H, each gauge's first-harmonic height H1 and mean
crest-to-trough height over H, the second harmonic over the first) and draws the gauges'
series against the theory's crest and trough levels (d +- H / 2).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import tomllib

import numpy as np

from sph2p_jax.measure import metrics


def read(run_dir: str) -> dict:
  """The run's motion, depth, gauges and series, and its waves' heights per gauge."""
  cfg = tomllib.loads(open(os.path.join(run_dir, "config.toml")).read())
  sc = cfg["scene"]
  [paddle] = [m for m in sc["moving"] if m.get("motion") == "sinusoidal"]
  stroke = 2.0 * abs(float(paddle["amplitude"][0]))
  period = 1.0 / float(paddle["frequency"])
  depth = max(w["origin"][1] + w["size"][1] for w in sc["water"])
  face = paddle["origin"][0] + paddle["size"][0]          # the paddle's face at rest
  theory = metrics.piston_waves(stroke, period, depth)
  data = np.genfromtxt(os.path.join(run_dir, "probes.csv"), delimiter=",", names=True)
  t = data["t"]
  gauges = {}
  far = float(sc["tank"][0])
  for g in cfg["probes"]["level"]:
    x = float(g["x"]) - face
    arrives = x / theory["cg"] + 2.0 * period
    # the long wave of the impulsive start, at sqrt(g d), back from the far wall
    echo = ((far - face) + (far - float(g["x"]))) / math.sqrt(9.81 * depth)
    until = min(float(t[-1]), echo)
    h = metrics.wave_height(t, data[g["name"]], period, (arrives, until))
    gauges[g["name"]] = {"x_from_paddle": x, "window_from": arrives, "window_to": until, **h}
  summary = json.loads(open(os.path.join(run_dir, "summary.json")).read())
  return {"dir": run_dir, "dp": sc["dp"], "stroke": stroke, "period": period,
          "thickness": float(paddle["size"][0]),
          "depth": depth, "theory": theory, "gauges": gauges, "t": t,
          "series": {g: data[g] for g in gauges}, "steps": summary.get("steps"),
          "run_s": summary.get("run_s"), "particles": summary["particles"]["total"]}


def row(r: dict) -> str:
  th = r["theory"]
  cells = [f"{g['H1'] / th['H']:.3f} / {g['crest_trough'] / th['H']:.3f} / "
           f"{g['H2'] / g['H1']:.2f}" for g in r["gauges"].values()]
  cost = (f"{r['particles']:,}, {r['steps']:,}, {r['run_s']:.0f} s"
          if r["steps"] and r["run_s"] else "-")
  out = " / ".join(f"{g['x_from_paddle']:.2f}" for g in r["gauges"].values())
  return (f"| dp {r['dp']:g}, S {r['stroke']:g} m, paddle {r['thickness']:g} m (gauges {out} m "
          f"out) | {th['H']:.4f} ({th['H'] / th['L']:.3f}) | " + " | ".join(cells)
          + f" | {cost} |")


def header(r: dict) -> str:
  names = [f"{n}: H1 / crest-trough over H, H2 / H1" for n in r["gauges"]]
  return ("| run | H theory [m] (H / L) | " + " | ".join(names)
          + " | particles, steps, stepping |\n|" + "---|" * (len(names) + 3))


def figure(runs: list[dict], path: str) -> None:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  names = list(runs[0]["gauges"])
  fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.6 * len(names)), sharex=True)
  for ax, name in zip(np.atleast_1d(axes), names):
    for r in runs:
      ax.plot(r["t"], r["series"][name], lw=1.0, label=f"dp {r['dp']:g}, S {r['stroke']:g} m")
    for r in runs:
      th, g = r["theory"], r["gauges"][name]
      for s in (1, -1):
        ax.axhline(r["depth"] + s * th["H"] / 2, color="k", ls=":", lw=0.8)
      ax.axvline(g["window_from"], color="grey", ls="--", lw=0.6)
      ax.axvline(g["window_to"], color="grey", ls="--", lw=0.6)
    ax.set_ylabel(f"{name} [m]\n{runs[0]['gauges'][name]['x_from_paddle']:.2f} m out")
    ax.grid(alpha=0.3)
  np.atleast_1d(axes)[0].legend(fontsize=8, loc="lower right")
  np.atleast_1d(axes)[-1].set_xlabel("t [s]")
  fig.suptitle("piston wavemaker: the level gauges against linear theory's d +- H/2 "
               "(dotted); the height is read between the dashed lines", fontsize=9)
  fig.tight_layout()
  fig.savefig(path, dpi=110)


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("runs", nargs="+")
  ap.add_argument("--figure", default=None)
  args = ap.parse_args(argv)
  runs = [read(d) for d in args.runs]
  print(header(runs[0]))
  for r in runs:
    print(row(r))
  if args.figure:
    figure(runs, args.figure)
    print(f"wrote {args.figure}")
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
