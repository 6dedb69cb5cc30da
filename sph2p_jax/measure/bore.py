"""A piston's bore against shallow-water theory (docs/validation.md, "A piston's bore"):
what ``python -m sph2p_jax metrics DIR`` prints for a run whose scene pushes a block of
scene.moving along x at a constant speed (motion = "linear": DualSPHysics' mvrect) into
still water in front of level gauges (configs/piston_bore.toml).

From the run's config.toml: the piston's speed U, its face at the start, the still depth
d (the water's top); from probes.csv each level gauge's series. At each gauge the front
is the first instant its level passes its still level (its mean before half the theory's
arrival time) plus half the theory's rise h1 - d; the level behind the front is its mean
over 0.3-1.3 s after the front, cut where the front's echo from the far wall could come
back (at the theory's front speed W, both ways); the front's speed is the first gauge's
distance to the last over the time between their fronts. Against ``metrics.bore``.
"""
from __future__ import annotations

import os

import numpy as np

from sph2p_jax.io import output, spec as spec_mod
from sph2p_jax.measure import metrics

BEHIND = (0.3, 1.3)        # [s] after the front: the window of the level behind it
TABLE_COLUMNS_BEFORE = ("run", "U [m/s] (U / sqrt(g d))", "h1 theory [m]")
TABLE_COLUMNS_AFTER = ("rise over theory's", "W theory / measured [m/s]",
                       "mass across the front, h1 (W - U) / (d W)",
                       "particles, steps, stepping")


def piston(spec):
  """The scene's piston: its block of scene.moving moving along x alone at a constant
  speed (motion "linear", velocity (U, 0[, 0]), U != 0), None if it has none."""
  for block in spec.scene.moving:
    v = block.velocity
    if (block.motion == "linear" and v is not None and float(v[0]) != 0.0
        and all(float(c) == 0.0 for c in v[1:])):
      return block
  return None


def run_bore(run_dir: str) -> dict:
  """The run's theory and, per level gauge, its front's time and the level behind it;
  the front's speed between the first and the last gauge. Raises ValueError for a run
  without a piston or with fewer than two level gauges, or where the front does not
  reach a gauge, or its window behind the front is cut to under 0.3 s."""
  spec = spec_mod.load_stored(os.path.join(run_dir, output.CONFIG))
  sc = spec.scene
  block = piston(spec)
  if block is None:
    raise ValueError("no piston: a block of scene.moving with motion = \"linear\" and a "
                     "velocity along x alone")
  gauges = sorted(spec.probes.level, key=lambda g: float(g.x))
  if len(gauges) < 2:
    raise ValueError("a bore's speed needs two level gauges (probes.level) ahead of the "
                     f"piston; the scene has {len(gauges)}")
  u = abs(float(block.velocity[0]))
  depth = float(sc.water_depth)
  g_abs = float(np.linalg.norm(sc.gravity))
  h1, w = metrics.bore(u, depth, g_abs)
  forward = float(block.velocity[0]) > 0
  face = float(block.origin[0] + block.size[0]) if forward else float(block.origin[0])
  far = float(sc.tank[0]) if forward else 0.0
  probes = output.read_probes(run_dir)
  t = probes["t"]
  start = float(block.start)
  out = {}
  for g in gauges:
    x = abs(float(g.x) - face)
    series = probes[g.name]
    arrival = start + x / w
    still = float(np.mean(series[t < start + 0.5 * x / w]))
    front = metrics.first_above(t, series, still + 0.5 * (h1 - depth))
    if front is None:
      raise ValueError(f"gauge {g.name}, {x:.2f} m from the piston: the front (the "
                       f"theory's at {arrival:.2f} s) never reaches it: run the scene "
                       "longer (time.t_end)")
    echo = start + (abs(far - face) + abs(far - float(g.x))) / w
    until = min(front + BEHIND[1], echo, float(t[-1]))
    if until - (front + BEHIND[0]) < 0.3:
      raise ValueError(f"gauge {g.name}: its level behind the front is read from "
                       f"{front + BEHIND[0]:.2f} s to {until:.2f} s (the run's end or "
                       "the far wall's echo), under 0.3 s: run the scene longer or "
                       "read a gauge nearer the piston")
    window = (t >= front + BEHIND[0]) & (t <= until)
    out[g.name] = {"x_from_piston": x, "still": still, "front": front,
                   "window": (front + BEHIND[0], until),
                   "behind": float(np.mean(series[window]))}
  first, last = out[gauges[0].name], out[gauges[-1].name]
  if last["front"] <= first["front"]:
    raise ValueError(f"the front reaches {gauges[-1].name} no later than "
                     f"{gauges[0].name}: not a bore running from the piston")
  w_measured = (last["x_from_piston"] - first["x_from_piston"]) / (last["front"] -
                                                                     first["front"])
  behind = float(np.mean([v["behind"] for v in out.values()]))
  summary = output.read_summary(run_dir) or {}
  return {"run": os.path.basename(os.path.normpath(run_dir)), "dp": sc.dp, "speed": u,
          "froude": u / np.sqrt(g_abs * depth), "depth": depth, "h1": h1, "w": w,
          "gauges": out, "w_measured": w_measured,
          "rise": float(np.mean([(v["behind"] - v["still"]) / (h1 - depth)
                                 for v in out.values()])),
          "mass": behind * (w_measured - u) / (depth * w_measured),
          "steps": summary.get("steps"), "run_s": summary.get("run_s"),
          "particles": (summary.get("particles") or {}).get("total")}


def table(runs: list[dict]) -> list[str]:
  """Markdown lines: a header, then a row a run (the level behind the front at each
  gauge, its rise over the theory's, the front's speed, the mass across the front)."""
  names = list(runs[0]["gauges"])
  cols = (TABLE_COLUMNS_BEFORE + (f"level behind the front at {' / '.join(names)} [m]",)
          + TABLE_COLUMNS_AFTER)
  lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
  for r in runs:
    levels = " / ".join(f"{r['gauges'][n]['behind']:.4f}" if n in r["gauges"] else "-"
                        for n in names)
    cost = (f"{r['particles']:,}, {r['steps']:,}, {r['run_s']:.0f} s"
            if r["steps"] and r["run_s"] and r["particles"] else "-")
    lines.append(f"| {r['run']}: dp {r['dp']:g} | {r['speed']:g} ({r['froude']:.3f}) | "
                 f"{r['h1']:.4f} | {levels} | {r['rise']:.2f} | {r['w']:.3f} / "
                 f"{r['w_measured']:.3f} | {r['mass']:.3f} | {cost} |")
  return lines
