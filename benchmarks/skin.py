"""The neighbour skin's cost in the flow: steps from a run's snapshots at several skins,
interleaved.

    python -m benchmarks.skin RUN_DIR [--skins 0.1,0.2,0.3] [--rounds 3] [--every 0.25]

A thicker skin (``numerics.skin``, in units of h) rebuilds the list less often (half the
skin over the fastest particle's travel a step) and stores more pairs in every row; which
wins depends on how wide the rows are and what a rebuild costs against a step, both of
which the rows in groups of eight changed for the two-phase loop (docs/performance.md,
"The skin of the two-phase scene, again"). The skin changes no rate (pairs beyond 2h are
masked), so this is a speed measurement alone. Here, for a finished run (its
config.toml and its snapshots, ``whole_vs_rest.flow_states``): for each skin, the scene
with that skin, and for each flow state a list allocated for it, all of one skin's lists
as wide as the widest of them (as a run's list is at its fullest); then ``--rounds``
rounds of CHUNKS_A_ROUND compiled chunks (``driver.Runner.run_chunk``, rebuilds
included) over every (skin, state), interleaved, so that every skin sees the same
moments of the host. Per skin: the mean over the states of their median ms per step, the
steps per rebuild, the row width. Writes benchmarks/results/skin-<machine>-<date>.json
and a PNG a run beside it (a key a run, ``--label``: runs measured the same day join one file).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from benchmarks.common import machine, write_result  # noqa: E402
from benchmarks.whole_vs_rest import flow_states  # noqa: E402

CHUNKS_A_ROUND = 4


def prepared(run_dir: str, skin: float, every: float) -> dict:
  """One skin's runner and its flow states' carries (compiled and warm): {skin, runner,
  width, states: [{t, carry, ms_per_step, rebuilds, steps}]}."""
  import jax
  from sph2p_jax import api
  from sph2p_jax.io import config
  from sph2p_jax.numerics import driver, health
  sc = api.build(config.load_scene(os.path.join(run_dir, "config.toml"),
                                   [f"numerics.skin={skin}"], []))
  search = api.make_search(sc)
  runner = driver.Runner(sc.physics, search, sc.limits, sc.spec.time.chunk)
  flow = flow_states(sc, run_dir, every)[1:]
  if not flow:
    raise ValueError(f"{run_dir}: no snapshot after t = 0 to start from")
  lists = [search.allocate(st.position) for _, st in flow]
  width = max(int(nb.idx.shape[-1]) for nb in lists)
  states = []
  for (t, st), nb in zip(flow, lists):
    if nb.idx.shape[-1] < width:
      nb = search.allocate(st.position, extra_capacity=width - nb.idx.shape[-1])
    hl = health.initial(float(st.time) + 1e3, st.density.dtype)  # far ahead: every step runs
    jax.block_until_ready(runner.run_chunk(st, nb, hl)[0].position)   # compile, warm
    states.append({"t": float(t), "carry": (st, nb, hl), "ms_per_step": [], "rebuilds": [],
                   "steps": []})
  return {"skin": skin, "runner": runner, "width": width, "states": states,
          "particles": int(sc.state.n), "steps_a_round": CHUNKS_A_ROUND * sc.spec.time.chunk}


def timed_rounds(skins: list, rounds: int) -> None:
  """``rounds`` rounds over every (skin, state) of ``prepared``'s, interleaved; appends
  each round's ms per step, rebuilds and steps to its state. Each round continues from
  the state the last one left (the flow goes on), so the rounds sample a stretch of it."""
  import jax
  for _ in range(rounds):
    for sk in skins:
      runner = sk["runner"]
      for s in sk["states"]:
        st, nb, hl = s["carry"]
        step0, rebuilds0 = int(st.step), int(hl.rebuilds)
        t0 = time.perf_counter()
        for _ in range(CHUNKS_A_ROUND):
          st, nb, hl = runner.run_chunk(st, nb, hl)[:3]
        jax.block_until_ready(st.position)
        dt = time.perf_counter() - t0
        if int(hl.cause) != 0:
          raise RuntimeError(f"skin {sk['skin']}: the steps from t = {s['t']:.2f} s failed "
                             f"a health check (cause {int(hl.cause)})")
        steps = int(st.step) - step0
        s["ms_per_step"].append(1e3 * dt / steps)
        s["rebuilds"].append(int(hl.rebuilds) - rebuilds0)
        s["steps"].append(steps)
        s["carry"] = (st, nb, hl)
  for sk in skins:      # lists that overflowed and were redone larger (the warm-up's too)
    sk["reallocations"] = sk["runner"].stats.reallocations


def record(sk: dict) -> dict:
  """One skin's record: its states' medians and their mean, the mean of their best
  rounds (this host's slowdowns come in bursts that a round's best escapes more often
  than its median), steps per rebuild."""
  states = [{k: s[k] for k in ("t", "ms_per_step", "rebuilds", "steps")} for s in sk["states"]]
  medians = [float(np.median(s["ms_per_step"])) for s in states]
  best = [float(np.min(s["ms_per_step"])) for s in states]
  steps = sum(sum(s["steps"]) for s in states)
  rebuilds = sum(sum(s["rebuilds"]) for s in states)
  return {"skin_h": sk["skin"], "width": sk["width"], "particles": sk["particles"],
          "states": states, "state_medians_ms_per_step": medians,
          "ms_per_step": float(np.mean(medians)), "ms_per_step_best": float(np.mean(best)),
          "steps_per_rebuild": steps / rebuilds if rebuilds else None,
          "reallocations": int(sk.get("reallocations", 0))}


def figure(records: list, path: str, title: str) -> None:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  fig, (ax, bx) = plt.subplots(1, 2, figsize=(7.2, 3.2))
  x = [r["skin_h"] for r in records]
  for r in records:
    ax.plot([r["skin_h"]] * len(r["state_medians_ms_per_step"]),
            r["state_medians_ms_per_step"], "o", ms=3, alpha=0.5, color="tab:blue")
  ax.plot(x, [r["ms_per_step"] for r in records], "-o", color="tab:blue",
          label="mean of the states' medians")
  ax.plot(x, [r["ms_per_step_best"] for r in records], "--", color="tab:blue",
          label="mean of the states' best rounds")
  ax.set_xlabel("skin [h]"); ax.set_ylabel("ms per step (rebuilds included)")
  ax.set_ylim(bottom=0); ax.grid(alpha=0.3); ax.legend(fontsize=7)
  bx.plot(x, [r["steps_per_rebuild"] or np.nan for r in records], "-o", color="tab:green",
          label="steps per rebuild")
  bx.set_xlabel("skin [h]"); bx.grid(alpha=0.3)
  b2 = bx.twinx()
  b2.plot(x, [r["width"] for r in records], "-s", color="tab:red", label="row width K")
  bx.set_ylabel("steps per rebuild", color="tab:green"); b2.set_ylabel("row width K", color="tab:red")
  fig.suptitle(title, fontsize=8)
  fig.tight_layout(); fig.savefig(path, dpi=110); plt.close(fig)


def parse_skins(text: str) -> list:
  try:
    skins = [float(s) for s in text.split(",") if s.strip()]
  except ValueError:
    raise ValueError(f"--skins takes numbers separated by commas (units of h), got {text!r}")
  if not skins or any(not s > 0 for s in skins):
    raise ValueError(f"--skins takes positive numbers (units of h), got {text!r}")
  return skins


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(prog="python -m benchmarks.skin",
                               description=__doc__.split("\n")[0])
  ap.add_argument("run", help="a finished run's directory (its config.toml and snapshots)")
  ap.add_argument("--skins", default="0.1,0.2,0.3", help="skins in units of h, comma-separated")
  ap.add_argument("--rounds", type=int, default=3, help="timed rounds of every (skin, state)")
  ap.add_argument("--every", type=float, default=0.25,
                  help="seconds between the flow states taken from the run's snapshots")
  ap.add_argument("--label", default="", help="what the run is, for the record and the figure")
  a = ap.parse_args(argv)
  try:
    skins = parse_skins(a.skins)
  except ValueError as e:
    ap.error(str(e))
  if a.rounds < 1:
    ap.error("--rounds must be at least 1")
  if not a.every > 0:
    ap.error("--every must be positive")
  if not os.path.isfile(os.path.join(a.run, "config.toml")):
    ap.error(f"{a.run}: no config.toml there (a run directory of `python -m sph2p_jax run`)")
  prepared_skins = [prepared(a.run, s, a.every) for s in skins]
  timed_rounds(prepared_skins, a.rounds)
  records = [record(sk) for sk in prepared_skins]
  for r in records:
    print(f"skin {r['skin_h']:.3f} h: K {r['width']}, {r['ms_per_step']:.3f} ms/step "
          f"(best rounds {r['ms_per_step_best']:.3f}), "
          f"a rebuild every {r['steps_per_rebuild'] or float('nan'):.1f} steps, "
          f"{r['reallocations']} reallocations", flush=True)
  label = a.label or os.path.basename(os.path.normpath(a.run))
  if label in ("machine", "suite", "started", "measured_at"):
    ap.error(f"--label {label!r} is a key of the results file: name the run otherwise")
  # one key a run: a second run's measurement on the same day joins the file
  path = write_result("skin", {"machine": machine(), label: {
      "run": os.path.abspath(a.run), "steps_a_round": prepared_skins[0]["steps_a_round"],
      "skin": records}})
  slug = "".join(c if c.isalnum() else "_" for c in label)
  figure(records, path.replace(".json", f"-{slug}.png"), label)
  print(f"wrote {path}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
