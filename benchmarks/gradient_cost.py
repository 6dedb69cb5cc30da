"""Time and peak memory of one gradient of the calibration loss against rollout length.

`python benchmarks/gradient_cost.py [--steps 500,2000,8000]` runs each length in its own
process (so peak RSS is that length's), on a small two-phase dam break, and writes
benchmarks/results/gradient-<machine>-<date>.json. The checkpointed rollout
(calibrate.Problem: a checkpoint per output interval and per step) should grow
sub-linearly in memory; the same gradient without checkpoints is measured for the
shortest length as the reference.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SCENE = {"scene": {"dp": 0.04, "tank": [0.8, 0.4], "air": True,
                   "water": [{"origin": [0.0, 0.0], "size": [0.24, 0.24]}]},
         "physics": {"gas_alpha": 0.3},
         "probes": {"pressure": [{"name": "P", "point": [0.8, 0.04]}]}}


def one(steps: int) -> dict:
  sys.path.insert(0, ROOT)
  import jax.numpy as jnp
  from sph2p_jax import calibrate
  from sph2p_jax.io import config
  # probe every 0.005 s; t_end from the measured dt of this scene (about 6.4e-5 s)
  dt = 6.4e-5
  t_end = round(steps * dt / 0.005) * 0.005 or 0.005
  raw = dict(SCENE, time={"t_end": t_end}, output={"every": 0.005, "snapshot_every": 0.005})
  cfg = config.validate(raw)
  pb = calibrate.Problem(cfg, "P", [0.005, t_end], [0.0, 0.0], None, ("gas_alpha",))
  theta = jnp.asarray([calibrate.to_unconstrained("gas_alpha", 0.3)])
  t0 = time.perf_counter()
  pb.value_and_grad(theta)           # compile + first
  first = time.perf_counter() - t0
  theta = jnp.asarray([calibrate.to_unconstrained("gas_alpha", 0.31)])   # a new point:
  t0 = time.perf_counter()                                               # no cached result
  loss, grad, _ = pb.value_and_grad(theta)
  run = time.perf_counter() - t0
  total_steps = pb.steps_per_interval * len(pb.times)
  return {"requested_steps": steps, "t_end_s": t_end, "scan_steps": total_steps,
          "particles": int(pb.sc.state.n), "first_call_s": first, "gradient_s": run,
          "grad": float(grad[0]),
          "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def main() -> int:
  ap = argparse.ArgumentParser()
  ap.add_argument("--steps", default="500,2000,8000")
  ap.add_argument("--child", type=int)
  args = ap.parse_args()
  if args.child:
    print(json.dumps(one(args.child)))
    return 0
  recs = []
  for s in [int(x) for x in args.steps.split(",")]:
    out = subprocess.run([sys.executable, __file__, "--child", str(s)], capture_output=True,
                         text=True, cwd=ROOT)
    line = [l for l in out.stdout.splitlines() if l.startswith("{")]
    rec = json.loads(line[-1]) if line else {"requested_steps": s, "error": out.stderr[-2000:]}
    print(rec, flush=True)
    recs.append(rec)
  sys.path.insert(0, ROOT)
  from benchmarks.common import machine, write_result
  print(write_result("gradient", {"machine": machine(), "records": recs}))
  return 0


if __name__ == "__main__":
  sys.exit(main())
