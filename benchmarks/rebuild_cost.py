"""A neighbour rebuild against a right-hand side, for each neighbour method.

    python -m benchmarks.rebuild_cost [--dp 0.04 0.02 0.01] [--repeats 3]

For the two-phase Zhou scene at rest (real air, and the soft air of
configs/fragments/soft_air.toml) at each dp: the time of one forced rebuild of the dense
list (``NeighbourSearch.rebuild``, jitted) by "sorted_cells" (cells.py) and by jax-md's
"cell_list", and of one right-hand side on that list (``rhs.rhs``, jitted), each the
best of three batches of ten calls, the methods interleaved, the median over the
repeats. Both methods' lists are checked to hold the same pairs. Issue 13 asks for
rebuilds that cost about one right-hand side or less. Writes
benchmarks/results/rebuild_cost-<machine>-<date>.json and a PNG beside it;
docs/performance.md, "A rebuild at the price of a right-hand side", reads them.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from benchmarks.common import ZHOU_TWO_PHASE, machine, write_result  # noqa: E402

SOFT_AIR = os.path.join(os.path.dirname(HERE), "configs", "fragments", "soft_air.toml")
SCENES = {"two-phase, real air": (), "two-phase, soft air": (SOFT_AIR,)}
METHODS = ("sorted_cells", "cell_list")


def best_ms(fn, *args, calls: int = 10, batches: int = 3) -> float:
  import jax
  jax.block_until_ready(fn(*args))
  best = float("inf")
  for _ in range(batches):
    t0 = time.perf_counter()
    for _ in range(calls):
      out = fn(*args)
    jax.block_until_ready(out)
    best = min(best, (time.perf_counter() - t0) / calls)
  return 1e3 * best


def scene_setup(dp: float, fragments):
  """(state, physics, {method: (search, list)}) of the scene at rest."""
  from sph2p_jax import api
  from sph2p_jax.io import config
  sc = api.build(config.load_scene(ZHOU_TWO_PHASE, [f"scene.dp={dp}"], fragments))
  out = {}
  for m in METHODS:
    nu = dataclasses.replace(sc.spec.numerics, neighbour_method=m)
    search = api.make_search(dataclasses.replace(sc, spec=dataclasses.replace(sc.spec, numerics=nu)))
    out[m] = (search, search.allocate(sc.state.position))
  return sc.state, sc.physics, out


def measure(dps, repeats: int) -> list:
  import jax
  from sph2p_jax.numerics import compiler, neighbours, rhs as rhs_mod
  records = []
  for dp in dps:
    for name, frags in SCENES.items():
      state, physics, lists = scene_setup(dp, frags)
      pairs = {m: neighbours.pair_set(nb) for m, (_, nb) in lists.items()}
      if pairs["sorted_cells"] != pairs["cell_list"]:
        raise AssertionError(f"dp {dp}, {name}: the methods' lists differ")
      search0, nb0 = lists["sorted_cells"]
      f_rhs = compiler.jit(lambda st, idx: rhs_mod.rhs(st, idx, physics, search0.format,
                                                  search0.fluid_rows))
      f_rebuild = {m: compiler.jit(s.rebuild) for m, (s, _) in lists.items()}
      for rep in range(repeats):
        rec = {"dp": dp, "scene": name, "repeat": rep, "particles": int(state.n),
               "row_width": int(nb0.idx.shape[1]), "stored_pairs": len(pairs["cell_list"]),
               "rhs_ms": best_ms(f_rhs, state, nb0.idx)}
        for m in METHODS:
          rec[f"{m}_rebuild_ms"] = best_ms(f_rebuild[m], state.position, lists[m][1])
        records.append(rec)
        print(f"  dp {dp} {name}: rhs {rec['rhs_ms']:.2f} ms, rebuild "
              + ", ".join(f"{m} {rec[f'{m}_rebuild_ms']:.2f} ms" for m in METHODS), flush=True)
  return records


def summary(records: list) -> list:
  out = []
  keys = sorted({(r["dp"], r["scene"]) for r in records}, key=lambda k: (-k[0], k[1]))
  for dp, name in keys:
    rs = [r for r in records if r["dp"] == dp and r["scene"] == name]
    med = lambda k: float(np.median([r[k] for r in rs]))
    row = {"dp": dp, "scene": name, "particles": rs[0]["particles"], "rhs_ms": med("rhs_ms")}
    for m in METHODS:
      row[f"{m}_rebuild_ms"] = med(f"{m}_rebuild_ms")
      row[f"{m}_rebuild_over_rhs"] = row[f"{m}_rebuild_ms"] / row["rhs_ms"]
    row["speedup"] = row["cell_list_rebuild_ms"] / row["sorted_cells_rebuild_ms"]
    out.append(row)
  return out


def figure(payload: dict, path: str) -> None:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  fig, ax = plt.subplots(figsize=(7, 3.8))
  for name, marker in zip(SCENES, ("o", "s")):
    rows = [r for r in payload["summary"] if r["scene"] == name]
    n = [r["particles"] for r in rows]
    for m, color in zip(METHODS, ("C0", "C3")):
      ax.plot(n, [r[f"{m}_rebuild_over_rhs"] for r in rows], marker=marker, color=color,
              label=f"{m}, {name}")
  ax.axhline(1.0, color="k", lw=0.8, ls=":")
  ax.set_xscale("log")
  ax.set_xlabel("particles (two-phase Zhou at rest)")
  ax.set_ylabel("one rebuild / one right-hand side")
  ax.set_title(f"dense neighbour rebuild, {payload['machine'].get('cpu', '')[:40]}", fontsize=9)
  ax.legend(fontsize=7)
  fig.tight_layout()
  fig.savefig(path, dpi=110)


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--dp", type=float, nargs="+", default=[0.04, 0.02, 0.01])
  ap.add_argument("--repeats", type=int, default=3)
  args = ap.parse_args(argv)
  records = measure(args.dp, args.repeats)
  payload = {"machine": machine(), "records": records, "summary": summary(records)}
  path = write_result("rebuild_cost", payload)
  figure(payload, path.replace(".json", ".png"))
  print(path)
  for r in payload["summary"]:
    print(f"dp {r['dp']} {r['scene']} ({r['particles']}): rhs {r['rhs_ms']:.2f} ms; rebuild "
          f"sorted_cells {r['sorted_cells_rebuild_ms']:.2f} ms "
          f"({r['sorted_cells_rebuild_over_rhs']:.2f} rhs), cell_list "
          f"{r['cell_list_rebuild_ms']:.2f} ms ({r['cell_list_rebuild_over_rhs']:.2f} rhs), "
          f"{r['speedup']:.1f}x")
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
