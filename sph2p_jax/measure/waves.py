"""A wavemaker run's waves against linear wavemaker theory (docs/validation.md, "A piston's
waves"): what ``python -m sph2p_jax metrics DIR`` prints and ``plot DIR`` draws
(figures/waves.png) for a run whose scene moves a paddle sinusoidally along x (scene.moving,
motion = "sinusoidal": DualSPHysics' mvrectsinu) in front of level gauges.

From the run's config.toml: the stroke 2 A, the period, the still depth (the water's top)
and the paddle's face at rest; from probes.csv each level gauge's series. Each gauge's
wave is read over whole periods (``metrics.wave_height``) from two periods after the
theory's wave front (the group velocity) reaches it until the long wave of the paddle's
impulsive start comes back from the far wall (at sqrt(g d)), or the run's end; against
``metrics.piston_waves`` (Biesel's transfer function).
"""
from __future__ import annotations

import math
import os

import numpy as np

from sph2p_jax.io import output, spec as spec_mod
from sph2p_jax.measure import metrics

TABLE_COLUMNS_BEFORE = ("run", "H theory [m] (H / L)")
TABLE_COLUMNS_AFTER = ("particles, steps, stepping",)


def paddle(spec):
  """The scene's wavemaker paddle: its block of scene.moving moving sinusoidally along x
  alone (None if it has none)."""
  for block in spec.scene.moving:
    if (block.motion == "sinusoidal" and float(block.amplitude[0]) != 0.0
        and all(float(a) == 0.0 for a in block.amplitude[1:])):
      return block
  return None


def run_waves(run_dir: str) -> dict:
  """The run's theory, and per level gauge its distance from the paddle's face, its
  window and ``metrics.wave_height``; with the series for the figure. Raises ValueError
  for a run without a paddle or without level gauges, or one too short to hold a whole
  period at a gauge after its front."""
  spec = spec_mod.load_stored(os.path.join(run_dir, output.CONFIG))
  sc = spec.scene
  block = paddle(spec)
  if block is None:
    raise ValueError("no wavemaker paddle: a block of scene.moving with motion = "
                     "\"sinusoidal\" along x alone")
  if not spec.probes.level:
    raise ValueError("no level gauges (probes.level) to read the waves at")
  stroke = 2.0 * abs(float(block.amplitude[0]))
  period = 1.0 / float(block.frequency)
  depth = sc.water_depth
  face = float(block.origin[0] + block.size[0])           # the paddle's face at rest
  g_abs = float(np.linalg.norm(sc.gravity))
  theory = metrics.piston_waves(stroke, period, depth, g_abs)
  probes = output.read_probes(run_dir)
  t = probes["t"]
  far = float(sc.tank[0])
  gauges = {}
  for g in spec.probes.level:
    x = float(g.x) - face
    start = x / theory["cg"] + 2.0 * period
    echo = ((far - face) + (far - float(g.x))) / math.sqrt(g_abs * depth)
    until = min(float(t[-1]), echo)
    if until - start < period:
      raise ValueError(f"gauge {g.name}, {x:.2f} m from the paddle: its waves are read "
                       f"from {start:.2f} s (two periods after the theory's front) to "
                       f"{until:.2f} s, less than a period of {period:g} s: run the "
                       f"scene longer (time.t_end) or read a gauge nearer the paddle")
    h = metrics.wave_height(t, probes[g.name], period, (start, until))
    gauges[g.name] = {"x_from_paddle": x, "window": (start, until), **h}
  summary = output.read_summary(run_dir) or {}
  return {"run": os.path.basename(os.path.normpath(run_dir)), "dp": sc.dp,
          "stroke": stroke, "period": period, "depth": depth,
          "thickness": float(block.size[0]), "theory": theory, "gauges": gauges,
          "t": t, "series": {n: probes[n] for n in gauges},
          "steps": summary.get("steps"), "run_s": summary.get("run_s"),
          "particles": (summary.get("particles") or {}).get("total")}


def table(runs: list[dict]) -> list[str]:
  """Markdown lines: a header, then a row a run (each gauge's first-harmonic height H1
  and mean crest-to-trough height over the theory's H, and the second harmonic over the
  first)."""
  names = list(runs[0]["gauges"])
  cols = (TABLE_COLUMNS_BEFORE + tuple(f"{n}: H1 / crest-trough over H, H2 / H1"
                                        for n in names) + TABLE_COLUMNS_AFTER)
  lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
  for r in runs:
    th = r["theory"]
    out = " / ".join(f"{g['x_from_paddle']:.2f}" for g in r["gauges"].values())
    cells = [f"{g['H1'] / th['H']:.3f} / {g['crest_trough'] / th['H']:.3f} / "
             f"{g['H2'] / g['H1']:.2f}" for g in r["gauges"].values()]
    cost = (f"{r['particles']:,}, {r['steps']:,}, {r['run_s']:.0f} s"
            if r["steps"] and r["run_s"] and r["particles"] else "-")
    lines.append(f"| {r['run']}: dp {r['dp']:g}, S {r['stroke']:g} m, paddle "
                 f"{r['thickness']:g} m (gauges {out} m out) | {th['H']:.4f} "
                 f"({th['H'] / th['L']:.3f}) | " + " | ".join(cells) + f" | {cost} |")
  return lines
