"""Validation metrics of a Zhou dam-break run against the experiment (host side, NumPy).

impact time at P: first crossing of 1 kPa; first peak: the maximum within 0.15 s after
impact; second peak: the maximum after t* = 4.5 (the re-entrant jet's impact, t* ~ 5.9
in Buchner's data); RMSE of p at P against Buchner P1 over t* = t sqrt(g/H) in [2.2, 7]
(the simulation interpolated onto the data's instants, both inside the run's span);
RMSE of the level at each gauge against Zhou's.
"""
from __future__ import annotations

import numpy as np

from sph2p_jax import data

IMPACT_THRESHOLD = 1000.0   # [Pa]
RMSE_WINDOW = (2.2, 7.0)    # t sqrt(g/H)


def rmse_against(t_sim, v_sim, t_ref, v_ref, window=None):
  """RMSE of the simulation linearly interpolated at the reference instants."""
  t_sim, v_sim = np.asarray(t_sim), np.asarray(v_sim)
  t_ref, v_ref = np.asarray(t_ref), np.asarray(v_ref)
  keep = (t_ref >= t_sim.min()) & (t_ref <= t_sim.max())
  if window is not None:
    keep &= (t_ref >= window[0]) & (t_ref <= window[1])
  if keep.sum() < 2:
    return None
  return float(np.sqrt(np.mean((np.interp(t_ref[keep], t_sim, v_sim) - v_ref[keep]) ** 2)))


def pressure_metrics(t, p) -> dict:
  t, p = np.asarray(t), np.asarray(p)
  out = {"impact_time_s": None, "first_peak_Pa": None, "first_peak_time_s": None,
         "second_peak_Pa": None, "second_peak_time_s": None, "rmse_buchner_P1_Pa": None}
  above = np.nonzero(p >= IMPACT_THRESHOLD)[0]
  if above.size:
    t_imp = float(t[above[0]])
    out["impact_time_s"] = t_imp
    w = (t >= t_imp) & (t <= t_imp + 0.15)
    k = np.argmax(np.where(w, p, -np.inf))
    out["first_peak_Pa"], out["first_peak_time_s"] = float(p[k]), float(t[k])
  late = t >= 4.5 / np.sqrt(data.G / data.H_COLUMN)
  if late.any():
    k = np.argmax(np.where(late, p, -np.inf))
    out["second_peak_Pa"], out["second_peak_time_s"] = float(p[k]), float(t[k])
  ref = data.load("buchner-P1")
  window = tuple(w / np.sqrt(data.G / data.H_COLUMN) for w in RMSE_WINDOW)
  out["rmse_buchner_P1_Pa"] = rmse_against(t, p, ref.t, ref.value, window)
  return out


def zhou_metrics(times, series: dict, pressure_probe: str | None,
                 gauges: dict) -> dict:
  """Metrics for the probes present; gauges maps probe name -> data set (zhou-H1/H2)."""
  out = {}
  if pressure_probe and pressure_probe in series:
    out["pressure"] = pressure_metrics(times, series[pressure_probe])
  for name, ds in gauges.items():
    if name in series:
      ref = data.load(ds)
      out[f"rmse_level_{name}_m"] = rmse_against(times, series[name], ref.t, ref.value)
  return out
