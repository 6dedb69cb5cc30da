"""The kick-drift scheme's rates against Verlet's: one right-hand side (rhs.rhs, what a
Verlet step evaluates) against rhs.split_rhs with its density rate at the kicked velocity
(what a kick-drift step evaluates: the right-hand side and a pass of eq. 3's velocity
term), on the two-phase Zhou scene at rest, compiled as the driver compiles them.

    python -m benchmarks.kick_drift [--dp 0.02 0.01] [--rounds 7] [--calls 10]

Rounds interleave the two programs (this host's speed drifts within minutes); each
program's figure is its best round's mean over ``calls`` calls. Writes
benchmarks/results/kick_drift-<machine>-<date>.json and a PNG beside it; docs/
performance.md, "The kick-drift scheme", reads them. A whole step adds the neighbour
update, the update of eq. 12-13 or of the kick-drift and the health check to these.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import jax  # noqa: E402

from benchmarks.common import ZHOU_TWO_PHASE, machine, write_result  # noqa: E402
from sph2p_jax import api  # noqa: E402
from sph2p_jax.io import config  # noqa: E402
from sph2p_jax.numerics import compiler  # noqa: E402
from sph2p_jax.numerics.rhs import rhs, split_rhs  # noqa: E402


def measure(dp: float, rounds: int = 7, calls: int = 10) -> dict:
  """{dp, particles, slots, one_ms, split_ms, ratio, rounds}: ms a call, best round."""
  sc = api.build(config.load_scene(ZHOU_TWO_PHASE, [f"scene.dp={dp}"]))
  search = api.make_search(sc)
  st, ph = sc.state, sc.physics
  pairs = search.allocate(st.position).idx
  fmt, rows = search.format, search.fluid_rows
  one = compiler.jit(lambda s, p: rhs(s, p, ph, fmt, rows))

  def kicked(s, p):          # as integrator.kick_drift_advance asks for it
    d, drho_dt = split_rhs(s, p, ph, fmt, rows)
    return d, drho_dt(s.velocity + 1e-6 * d.accel)

  split = compiler.jit(kicked)
  programs = {"one": one, "split": split}
  for f in programs.values():
    jax.block_until_ready(f(st, pairs))
  times = {name: [] for name in programs}
  for _ in range(rounds):
    for name, f in programs.items():
      t0 = time.perf_counter()
      for _ in range(calls):
        out = f(st, pairs)
      jax.block_until_ready(out)
      times[name].append((time.perf_counter() - t0) / calls * 1e3)
  one_ms, split_ms = min(times["one"]), min(times["split"])
  return {"dp": dp, "particles": int(st.n), "slots": int(pairs.size), "one_ms": one_ms,
          "split_ms": split_ms, "ratio": split_ms / one_ms, "rounds": times}


def figure(records: list, path: str) -> None:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  fig, ax = plt.subplots(figsize=(6, 3.5))
  x = range(len(records))
  ax.bar([i - 0.2 for i in x], [r["one_ms"] for r in records], 0.4,
         label="rhs (a Verlet step's evaluation)")
  ax.bar([i + 0.2 for i in x], [r["split_ms"] for r in records], 0.4,
         label="split_rhs + eq. 3 of the kick (a kick-drift step's)")
  for i, r in zip(x, records):
    ax.annotate(f"{r['ratio']:.2f}x", (i + 0.2, r["split_ms"]), ha="center",
                textcoords="offset points", xytext=(0, 3), fontsize=8)
  ax.set_xticks(list(x), [f"dp {r['dp']:g}\n{r['particles']:,} particles" for r in records])
  ax.set_ylabel("ms a call (best round)")
  ax.set_title("Two-phase Zhou at rest: the rates of one step", fontsize=9)
  ax.legend(fontsize=7)
  fig.tight_layout()
  fig.savefig(path, dpi=110)
  plt.close(fig)


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--dp", type=float, nargs="+", default=[0.02, 0.01])
  ap.add_argument("--rounds", type=int, default=7)
  ap.add_argument("--calls", type=int, default=10)
  args = ap.parse_args(argv)
  records = [measure(dp, args.rounds, args.calls) for dp in args.dp]
  path = write_result("kick_drift", {"machine": machine(), "records": records})
  figure(records, path.replace(".json", ".png"))
  print(path)
  for r in records:
    print(f"dp {r['dp']:<5g} {r['particles']:>7,} particles: rhs {r['one_ms']:.2f} ms, "
          f"split {r['split_ms']:.2f} ms, {r['ratio']:.2f}x")
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
