"""Where a right-hand side's time goes, kernel by kernel: the pair loop of each physics path.

    python -m benchmarks.pair_loop [--dp 0.02] [--rounds 5] [--calls 20]

The single-phase Zhou scene at rest, one dense list, and the right-hand side (``rhs.rhs``,
jitted) under physics variants that change only which code paths run, not the particles
or the rows: the water-only path, the two-phase path (``Physics.two_phase``: per-particle
phase constants, the inter-phase viscosity, the gas correction) with no air particle in
the scene, the impedance pressure form, the air's shifting. Each call is traced with
``jax.profiler`` and the compiled program's fused kernels are timed from the trace (the
sum of their events, per call); "pair loop" is the largest (the fused pass over the
fluid rows, rhs.pair_sums), "ns per slot" its time over the fluid rows times the row
width. The variants are interleaved round by round and the best round kept (the median
beside it): this host's speed moves 20-30 % within minutes and at its noisiest a kernel's
time doubles from one call batch to the next, which only adds to the time.
The soft-air scene (configs/fragments/soft_air.toml with scene.air_top = 0.6) is timed
the same way for its own rows. Writes benchmarks/results/pair_loop-<machine>-<date>.json
and a PNG beside it; docs/performance.md, "Where a two-phase right-hand side's time
goes", reads them.
"""
from __future__ import annotations

import argparse
import glob
import gzip
import json
import os
import re
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from benchmarks.common import ZHOU_TWO_PHASE, machine, write_result  # noqa: E402

SOFT_AIR = os.path.join(os.path.dirname(HERE), "configs", "fragments", "soft_air.toml")
# name: Physics fields replaced on the single-phase scene's physics (the same rows)
WATER_ONLY = "water only (single-phase)"   # what slot_over_water_only divides by
VARIANTS = {
    WATER_ONLY: {},
    "two-phase path, no air": {"two_phase": True},
    "two-phase + impedance": {"two_phase": True, "pressure_form": "impedance"},
    "two-phase + impedance + air shifting": {"two_phase": True,
                                             "pressure_form": "impedance",
                                             "shifting": "air"},
    "water only + shifting": {"shifting": "air"},
}
SOFT_SCENE = "soft air, air_top 0.6 (its own rows)"


def kernel_names(compiled_text: str) -> set:
  """The instruction names of a compiled program's entry computation (its kernels)."""
  entry = compiled_text[compiled_text.index("ENTRY"):]
  return set(re.findall(r"^\s*(?:ROOT\s+)?%?([\w.\-]+) = ", entry, flags=re.M))


def kernel_ms(events, names: set, calls: int) -> dict:
  """{kernel: ms per call} from a perfetto trace's events: the summed durations of the
  complete events ("ph" X, microseconds) named as one of the program's kernels."""
  tot = {}
  for e in events:
    if e.get("ph") == "X" and e.get("name") in names:
      tot[e["name"]] = tot.get(e["name"], 0.0) + float(e.get("dur", 0.0))
  return {k: v / calls / 1000.0 for k, v in tot.items()}


def traced_kernels(fn, args, names: set, calls: int) -> dict:
  """{kernel: ms per call} of ``calls`` calls of ``fn`` (jitted or compiled) traced by
  jax.profiler."""
  import jax
  with tempfile.TemporaryDirectory() as d:
    with jax.profiler.trace(d, create_perfetto_trace=True):
      for _ in range(calls):
        out = fn(*args)
      jax.block_until_ready(out)
    path = glob.glob(os.path.join(d, "**", "perfetto_trace.json.gz"), recursive=True)
    if not path:
      raise RuntimeError("jax.profiler wrote no perfetto trace")
    with gzip.open(path[0]) as f:
      ev = json.load(f)
  return kernel_ms(ev["traceEvents"] if isinstance(ev, dict) else ev, names, calls)


def _case(cfg_overrides, fragments=(), physics_changes=None):
  """(the compiled right-hand side, its args, its kernel names, slots of the pair loop)."""
  import jax
  from sph2p_jax import api
  from sph2p_jax.io import config
  from sph2p_jax.numerics import compiler
  from sph2p_jax.numerics.rhs import rhs
  sc = api.build(config.load_scene(ZHOU_TWO_PHASE, cfg_overrides, fragments))
  search = api.make_search(sc)
  nbrs = search.allocate(sc.state.position)
  physics = sc.physics.replace(**(physics_changes or {}))
  fn = compiler.jit(lambda st, idx, ph: rhs(st, idx, ph, search.format, search.fluid_rows))
  args = (sc.state, nbrs.idx, physics)
  fn = fn.lower(*args).compile()        # the executable timed is the one whose names are read
  names = kernel_names(fn.as_text())
  jax.block_until_ready(fn(*args).accel)
  rows = search.fluid_rows if search.fluid_rows is not None else sc.state.n
  return fn, args, names, int(rows) * int(nbrs.idx.shape[1])


def measure(dp: float, rounds: int, calls: int) -> list:
  cases = {name: _case([f"scene.dp={dp}", "scene.air=false"], physics_changes=ch)
           for name, ch in VARIANTS.items()}
  cases[SOFT_SCENE] = _case([f"scene.dp={dp}", "scene.air_top=0.6"], (SOFT_AIR,))
  records = []
  for rnd in range(rounds):
    for name, (fn, args, names, slots) in cases.items():
      ms = traced_kernels(fn, args, names, calls)
      loop = max(ms, key=ms.get)
      records.append({"dp": dp, "variant": name, "round": rnd, "slots": slots,
                      "pair_loop": loop, "pair_loop_ms": ms[loop],
                      "kernels_ms": float(sum(ms.values()))})
      print(f"  round {rnd} {name}: pair loop {ms[loop]:.3f} ms ({loop}), all kernels "
            f"{sum(ms.values()):.3f} ms", flush=True)
  return records


def summary(records: list) -> list:
  out = []
  for name in dict.fromkeys(r["variant"] for r in records):
    rs = [r for r in records if r["variant"] == name]
    loop = float(np.min([r["pair_loop_ms"] for r in rs]))
    out.append({"variant": name, "slots": rs[0]["slots"], "pair_loop_ms": loop,
                "pair_loop_median_ms": float(np.median([r["pair_loop_ms"] for r in rs])),
                "kernels_ms": float(np.min([r["kernels_ms"] for r in rs])),
                "ns_per_slot": loop * 1e6 / rs[0]["slots"], "rounds": len(rs)})
  base = next((r for r in out if r["variant"] == WATER_ONLY), out[0])["ns_per_slot"]
  for row in out:
    row["slot_over_water_only"] = row["ns_per_slot"] / base
  return out


def figure(payload: dict, path: str) -> None:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  rows = payload["summary"]
  fig, ax = plt.subplots(figsize=(7, 3.6))
  y = np.arange(len(rows))
  ax.barh(y, [r["ns_per_slot"] for r in rows], color=["C0"] * (len(rows) - 1) + ["C3"])
  ax.set_yticks(y, [r["variant"] for r in rows], fontsize=7)
  ax.invert_yaxis()
  ax.set_xlabel("pair loop: ns per row slot (fluid rows x row width)")
  ax.set_title(f"right-hand side's pair loop, dp {payload['dp']}, "
               f"{payload['machine'].get('cpu', '')[:40]}", fontsize=9)
  fig.tight_layout()
  fig.savefig(path, dpi=110)


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--dp", type=float, default=0.02)
  ap.add_argument("--rounds", type=int, default=9)
  ap.add_argument("--calls", type=int, default=20)
  args = ap.parse_args(argv)
  records = measure(args.dp, args.rounds, args.calls)
  payload = {"machine": machine(), "dp": args.dp, "records": records,
             "summary": summary(records)}
  path = write_result("pair_loop", payload)
  figure(payload, path.replace(".json", ".png"))
  print(path)
  for r in payload["summary"]:
    print(f"{r['variant']}: pair loop {r['pair_loop_ms']:.3f} ms, {r['ns_per_slot']:.2f} ns "
          f"a slot ({r['slot_over_water_only']:.2f}x water only), all kernels "
          f"{r['kernels_ms']:.3f} ms")
  return 0


if __name__ == "__main__":
  sys.exit(main())
