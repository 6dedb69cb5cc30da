"""A collapsing column's surge front against the records of Martin & Moyce (1952) and
Koshizuka & Oka (1996): what ``python -m sph2p_jax metrics DIR`` prints and ``plot DIR``
draws (figures/surge.png) for a run of a column twice as high as wide (docs/validation.md,
"Surge fronts").

The records follow the front of a column a wide and 2a high (Martin & Moyce's n^2 = 2)
released against a back wall onto a dry floor, nondimensional by a: Z = z / a (z the
front's distance from the back wall) over T = t sqrt(2 g / a). A scene of one such column
at the tank's left corner (``column``) compares with all three by similarity, whatever its
a: its front probe (probes.front: the leading edge of the water body) read as Z(T) and
interpolated at each record's instants that the run covers before its front comes within
a of the far wall, and before the probe loses it (``LOST_Z``: at a coarse dp the late
layer is thinner than the probe's particles a bin). Per record (``front_metrics``): the
RMSE of Z, the mean of the run's Z minus the record's, the record's lag (the median over
its points of the instant it reaches its Z less the instant the run does: the release of
a real column takes time that a simulated one, free at t = 0, does not), the RMSE of Z
with the run's front delayed by that lag, and the front's speed dZ/dT over the record's
second half, the record's and the run's (shallow-water theory, Ritter's, gives 2 for n^2
= 2: dz/dt = 2 sqrt(g 2a)).
"""
from __future__ import annotations

import math
import os

import numpy as np

from sph2p_jax.io import data, output, spec as spec_mod
from sph2p_jax.measure import metrics

SIMILAR = 0.01                  # the relative tolerance of the column's aspect
RITTER_SPEED = 2.0 * math.sqrt(data.FRONT_ASPECT / 2.0)   # dZ/dT = 2 n / sqrt(2)
# a front on a dry floor does not retreat before it meets a wall: the probe's front falling
# a column's width (Z by 1) behind the furthest it has read has lost the layer (too thin
# for probes.front's min_particles at the run's dp), and is not compared from there
LOST_Z = 1.0
TABLE_COLUMNS = ("run", "record (a)", "points", "RMSE of Z", "mean Z, run - record",
                 "record's lag in T (median)", "RMSE of Z, the run delayed by the lag",
                 "dZ/dT late: record / run")


def column(spec) -> float:
  """The column's width a [m] of a scene of one water column at the tank's left corner
  twice as high as wide (within 1 %); raises ValueError saying what differs."""
  block = metrics.corner_column(spec, "the surge-front records")
  a, height = float(block.size[0]), float(block.size[-1])
  if abs(height / a / data.FRONT_ASPECT - 1.0) > SIMILAR:
    raise ValueError(f"the column is {height / a:.3f} times as high as wide; the surge-front "
                     f"records' columns are {data.FRONT_ASPECT:g} times (Martin & Moyce's "
                     "n^2 = 2)")
  if not spec.probes.front:
    raise ValueError("no front probe (probes.front) to read the surge front with")
  return a


def reference(name: str) -> tuple[np.ndarray, np.ndarray]:
  """A record as (T, Z)."""
  s = data.load(name)
  a = data.FRONT_WIDTH[name]
  return s.t * math.sqrt(2.0 * data.G / a), s.value / a


def _slope(t, z) -> float:
  return float(np.polyfit(t, z, 1)[0])


def front_metrics(T, Z, ref_T, ref_Z, reach: float | None = None) -> dict:
  """The run's Z(T) against a record's points (module docstring). ``reach``: the Z the
  run's front can have before the far wall stops it; the record's points the run covers
  in T, before its Z passes ``reach`` and before its probe loses the front (Z falling
  ``LOST_Z`` behind its furthest: "lost_T", the instant) are compared ("points"); fewer
  than three give Nones."""
  T, Z = np.asarray(T, float), np.asarray(Z, float)
  ref_T, ref_Z = np.asarray(ref_T, float), np.asarray(ref_Z, float)
  end = T.max()
  if reach is not None and np.any(Z >= reach):
    end = min(end, T[np.argmax(Z >= reach)])
  lost = Z < np.maximum.accumulate(Z) - LOST_Z
  lost_T = float(T[np.argmax(lost)]) if lost.any() else None
  if lost_T is not None:
    end = min(end, lost_T)
  keep = (ref_T >= T.min()) & (ref_T <= end)
  out = {"points": int(keep.sum()), "lost_T": lost_T, "rmse_Z": None, "mean_dZ": None,
         "lag_T": None, "rmse_Z_delayed": None, "slope_record": None, "slope_run": None}
  if keep.sum() < 3:
    return out
  rt, rz = ref_T[keep], ref_Z[keep]
  run_z = np.interp(rt, T, Z)
  out["rmse_Z"] = float(np.sqrt(np.mean((run_z - rz) ** 2)))
  out["mean_dZ"] = float(np.mean(run_z - rz))
  # the instant the run's front first reaches each of the record's Z (its Z rises, with
  # ripples: the first crossing), where it does
  lags = [t_ref - T[np.argmax(Z >= z)] for t_ref, z in zip(rt, rz) if np.any(Z >= z)]
  out["lag_T"] = float(np.median(lags)) if lags else None
  if lags:            # the run's front delayed by the lag (Z at rest before its start)
    delayed = np.interp(rt - out["lag_T"], T, Z, left=Z[0])
    out["rmse_Z_delayed"] = float(np.sqrt(np.mean((delayed - rz) ** 2)))
  late = rt >= rt[0] + 0.5 * (rt[-1] - rt[0])
  if late.sum() >= 2:
    out["slope_record"] = _slope(rt[late], rz[late])
    w = (T >= rt[late][0]) & (T <= rt[late][-1])
    if w.sum() >= 2:
      out["slope_run"] = _slope(T[w], Z[w])
  return out


def run_surge(run_dir: str) -> dict:
  """A run's a and Z(T) from its first front probe, and per record ``front_metrics``.
  Raises ValueError for a scene of another shape or without a front probe."""
  spec = spec_mod.load_stored(os.path.join(run_dir, output.CONFIG))
  a = column(spec)
  probe = spec.probes.front[0].name
  probes = output.read_probes(run_dir)
  T = probes["t"] * math.sqrt(2.0 * data.G / a)
  Z = probes[probe] / a
  reach = float(spec.scene.tank[0]) / a - 1.0
  records = {name: front_metrics(T, Z, *reference(name), reach=reach)
             for name in data.FRONT_WIDTH}
  return {"run": os.path.basename(os.path.normpath(run_dir)), "a": a, "dp": spec.scene.dp,
          "air": spec.scene.air, "probe": probe, "T": T, "Z": Z, "records": records}


def _num(v, fmt=".3f"):
  return "-" if v is None else format(v, fmt)


def table(runs: list[dict]) -> list[str]:
  """Markdown lines: a header, then a row a (run, record)."""
  lines = ["| " + " | ".join(TABLE_COLUMNS) + " |", "|" + "---|" * len(TABLE_COLUMNS)]
  for r in runs:
    phase = "two-phase" if r["air"] else "single-phase"
    label = f"{r['run']}: {phase}, a {r['a']:g} m, dp {r['dp']:g} (a/{r['a'] / r['dp']:.0f})"
    for name, m in r["records"].items():
      lines.append("| " + " | ".join((
          label, f"{name} ({1000 * data.FRONT_WIDTH[name]:.1f} mm)",
          str(m["points"]) + ("" if m["lost_T"] is None else
                              f" (the probe lost the front at T {m['lost_T']:.2f})"),
          _num(m["rmse_Z"]), _num(m["mean_dZ"], "+.3f"), _num(m["lag_T"], "+.3f"),
          _num(m["rmse_Z_delayed"]),
          f"{_num(m['slope_record'], '.2f')} / {_num(m['slope_run'], '.2f')}")) + " |")
  return lines
