"""The dense pair loop over the fluid rows alone against every row (walls' included).

    python -m benchmarks.rows [--dp 0.02] [--repeats 3] [--steps 256]

A scene builds the fluid first and then the walls, so a dense list's first rows are the
fluid's (neighbours.NeighbourSearch.fluid_rows): the right-hand side runs its pair loop
over those rows alone and the adami wall pressure over the wall rows alone
(rhs.pair_sums). Here the two are timed in turn, interleaved, on the Zhou scene from rest
(``common.timed_steps``: the same scene, list and compiled chunk shape, only the rows
the loops visit differ): single-phase, two-phase with real air, and two-phase with
configs/fragments/soft_air.toml. Writes benchmarks/results/rows-<machine>-<date>.json
and a PNG beside it (ms per step, the median of the repeats, each setting).
docs/performance.md, "Wall rows", reads them.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from benchmarks.common import machine, timed_steps, write_result  # noqa: E402

SOFT_AIR = os.path.join(os.path.dirname(HERE), "configs", "fragments", "soft_air.toml")
# each scene: (overrides, fragments)
SCENES = {"single-phase": (["scene.air=false"], ()),
          "two-phase, real air": ([], ()),
          "two-phase, soft air": ([], (SOFT_AIR,))}


def measure(dp: float, repeats: int, steps: int) -> list:
  out = []
  for rep in range(repeats):
    for name, (ov, frags) in SCENES.items():
      for rows in (False, True):
        r = timed_steps([f"scene.dp={dp}"] + ov, steps=steps, fluid_rows=rows,
                        fragments=frags)
        r |= {"scene": name, "repeat": rep, "fluid_rows_only": rows}
        out.append(r)
        print(f"  {name} rows {'fluid' if rows else 'all'}: {r['s_per_step'] * 1e3:.2f} ms/step",
              flush=True)
  return out


def summary(records: list) -> dict:
  res = {}
  for name in SCENES:
    ms = {rows: float(np.median([1e3 * r["s_per_step"] for r in records
                                 if r["scene"] == name and r["fluid_rows_only"] == rows]))
          for rows in (False, True)}
    res[name] = {"all_rows_ms": ms[False], "fluid_rows_ms": ms[True],
                 "ratio": ms[True] / ms[False]}
  return res


def figure(payload: dict, path: str) -> None:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  s = payload["summary"]
  names = list(s)
  x = np.arange(len(names))
  fig, ax = plt.subplots(figsize=(7, 3.6))
  ax.bar(x - 0.2, [s[n]["all_rows_ms"] for n in names], 0.4, label="every row")
  ax.bar(x + 0.2, [s[n]["fluid_rows_ms"] for n in names], 0.4,
         label="fluid rows (and wall rows for adami)")
  for i, n in enumerate(names):
    ax.text(i + 0.2, s[n]["fluid_rows_ms"], f"{s[n]['ratio']:.2f}x", ha="center", va="bottom")
  ax.set_xticks(x, names)
  ax.set_ylabel("ms per step, from rest (median)")
  ax.set_title(f"Zhou dam break, dp = {payload['dp']}, {payload['machine'].get('cpu', '')[:40]}",
               fontsize=9)
  ax.legend(fontsize=8)
  fig.tight_layout()
  fig.savefig(path, dpi=110)


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--dp", type=float, default=0.02)
  ap.add_argument("--repeats", type=int, default=3)
  ap.add_argument("--steps", type=int, default=256)
  args = ap.parse_args(argv)
  records = measure(args.dp, args.repeats, args.steps)
  payload = {"dp": args.dp, "steps": args.steps, "machine": machine(), "records": records,
             "summary": summary(records)}
  path = write_result("rows", payload)
  figure(payload, path.replace(".json", ".png"))
  print(path)
  for name, v in payload["summary"].items():
    print(f"{name}: {v['all_rows_ms']:.2f} -> {v['fluid_rows_ms']:.2f} ms/step ({v['ratio']:.2f}x)")
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
