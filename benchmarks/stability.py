"""Stability map of the Zhou (1999) two-phase dam break at a coarse resolution.

    python benchmarks/stability.py [--dp 0.06] [--t-end 1.0] [--only NAME,...] [--extended]

Runs configs/zhou1999_two_phase.toml (with ``--set``-style overrides) over:
  * the base configuration: the corrected two-phase model, cfl 0.2, delta 0.1,
    gas_alpha 0.5, pressure form "interface", visc_alpha 0.1, float32;
  * one-factor-at-a-time variations of it: delta 0, gas_alpha 0, visc_alpha 0 and 0.01,
    float64 (the cfl, pressure-form and phase variations are in the sweep below);
  * the cfl sweep (0.1, 0.2, 0.4, 0.7, 1.0) crossed with the pressure form (interface,
    printed) and the phase (two-phase with gas_alpha 0.5, single-phase);
  * with --extended, cfl 0.3 for every row of the sweep, and the uncorrected
    two-phase model (gas_alpha 0) at cfl 0.3, 0.4, 0.7 and 1.0 (its cfl 0.2 is the
    one-factor run).

For each run: reached t_end or not, and if not when and why (the health diagnostic);
the pressure noise at P (RMS of P minus its centred moving average over 0.05 s, sampled
at output.every), over the whole run and from the impact on; the mixing index (sph2p_jax.measure.mixing) at the end, or at the last output
instant before a failure; the largest |rho/rho0 - 1| per phase over the output
instants; steps, compile and wall time. Writes benchmarks/results/stability-<machine>-
<date>.json (rewritten after every run, so a stopped grid keeps what it finished) and a
PNG beside it. docs/stability.md reads the map.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
  sys.path.insert(0, ROOT)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks import common  # noqa: E402
from sph2p_jax import api  # noqa: E402
from sph2p_jax.numerics import driver, health
from sph2p_jax.measure import mixing, probes
from sph2p_jax.io import config
from sph2p_jax.physics.state import AIR, FLUID, WATER, counts  # noqa: E402

CFLS = (0.1, 0.2, 0.4, 0.7, 1.0)
FORMS = ("interface", "printed")
# The map of docs/stability.md was measured with DBC walls and no particle shifting
# (before 2026-12-15), c = 10 sqrt(gL), Monaghan's switched viscosity, h = 1.5 dp with 3
# wall layers and the paper's equal-B air (before 2026-12-17), and the paper's Verlet
# without the tank's bound (before 2026-12-25); all are pinned so that a re-run measures
# the same thing (re-measuring it with the current defaults is open work).
BASE = {"time.cfl": 0.2, "physics.delta": 0.1, "physics.gas_alpha": 0.5,
        "physics.pressure_form": "interface", "scene.air": True,
        "physics.visc_alpha": 0.1, "numerics.precision": "float32",
        "walls.model": "dbc", "walls.slip": "no_slip", "physics.shifting": "none",
        "physics.u_max": 0.0, "physics.viscosity_form": "monaghan",
        "scene.h_factor": 1.5, "scene.boundary_layers": 3,
        "physics.c_air_rule": "equal_b", "time.scheme": "verlet", "walls.confine": "none"}
NOISE_WINDOW = 0.05   # [s]


def grid(extended: bool = False) -> list[dict]:
  """The runs: name, group and overrides of the base (float64 last: it flips x64 on)."""
  runs = []
  for air in (True, False):
    for form in FORMS:
      for cfl in CFLS:
        phase = "two-phase" if air else "single-phase"
        ov = {"time.cfl": cfl, "physics.pressure_form": form, "scene.air": air}
        if not air:
          ov["physics.gas_alpha"] = 0.0   # no gas term is compiled without air
        runs.append({"name": f"{phase}/{form}/cfl={cfl:g}", "group": "cfl sweep",
                     "overrides": ov})
  if extended:   # the edge of the two-phase map, and the uncorrected model across it
    for air in (True, False):
      for form in FORMS:
        phase = "two-phase" if air else "single-phase"
        ov = {"time.cfl": 0.3, "physics.pressure_form": form, "scene.air": air}
        if not air:
          ov["physics.gas_alpha"] = 0.0
        runs.append({"name": f"{phase}/{form}/cfl=0.3", "group": "cfl sweep",
                     "overrides": ov})
    for cfl in (0.3, 0.4, 0.7, 1.0):
      runs.append({"name": f"two-phase uncorrected/interface/cfl={cfl:g}",
                   "group": "cfl sweep, gas_alpha 0",
                   "overrides": {"time.cfl": cfl, "physics.gas_alpha": 0.0}})
  for name, ov in (("delta=0", {"physics.delta": 0.0}),
                   ("gas_alpha=0 (uncorrected)", {"physics.gas_alpha": 0.0}),
                   ("visc_alpha=0", {"physics.visc_alpha": 0.0}),
                   ("visc_alpha=0.01", {"physics.visc_alpha": 0.01}),
                   ("float64", {"numerics.precision": "float64"})):
    runs.append({"name": name, "group": "one factor", "overrides": ov})
  return runs


def _toml(v) -> str:
  if isinstance(v, bool):
    return "true" if v else "false"
  if isinstance(v, str):
    return f'"{v}"'
  return repr(v)


def overrides_for(run: dict, dp: float, t_end: float, every: float) -> list[str]:
  ov = dict(BASE)
  ov.update(run["overrides"])
  ov.update({"scene.dp": dp, "time.t_end": t_end, "output.every": every,
             "output.snapshot_every": every})
  return [f"{k}={_toml(v)}" for k, v in ov.items()]


def pressure_noise(p, every: float, window: float = NOISE_WINDOW):
  """RMS of p minus its centred moving average over ``window`` s (None if too short)."""
  p = np.asarray(p, float)
  k = int(round(window / every)) + 1          # samples spanning the window
  if p.size < k + 2:
    return None
  ma = np.convolve(p, np.ones(k) / k, mode="valid")
  hp = p[k // 2: k // 2 + ma.size] - ma
  return float(np.sqrt(np.mean(hp**2)))


_RUNNERS: dict = {}


def runner_for(search, limits, chunk: int, physics) -> driver.Runner:
  """One driver.Runner per search: its compiled chunk takes the physics as an argument,
  so the runs of the grid that differ only in coefficients (cfl, delta, gas_alpha,
  visc_alpha) share it, and a fresh allocation of the same capacity matches it
  (driver.Runner.allocate). Its counters are reset for each run."""
  key = (id(search), limits, chunk)
  if key not in _RUNNERS:
    _RUNNERS[key] = driver.Runner(physics, search, limits, chunk)
  runner = _RUNNERS[key]
  runner.stats = driver.Stats(neighbour_method=search.method)
  return runner


_SEARCHES: dict = {}


def search_for(sc):
  """One neighbour search per particle set (same dp, phase and precision)."""
  spec = sc.spec
  key = (spec.scene.dp, spec.scene.air, spec.numerics.precision,
         spec.numerics.neighbour_format, sc.state.n)
  if key not in _SEARCHES:
    _SEARCHES[key] = api.make_search(sc)
  return _SEARCHES[key]


def _impact_time(t, p):
  """First output instant with P >= 1 kPa (metrics.IMPACT_THRESHOLD), or None."""
  from sph2p_jax.measure.metrics import IMPACT_THRESHOLD
  above = np.nonzero(np.asarray(p) >= IMPACT_THRESHOLD)[0]
  return float(t[above[0]]) if above.size else None


def _noise_after_impact(t, p, every: float):
  t0 = _impact_time(t, p)
  if t0 is None:
    return None
  return pressure_noise(np.asarray(p)[np.asarray(t) >= t0], every)


def density_error(physics, phase):
  rho0 = physics.rho0_water if phase == WATER else physics.rho0_air

  def fn(s):
    m = (s.kind == FLUID) & (s.phase == phase)
    return jnp.max(jnp.where(m, jnp.abs(s.density / rho0 - 1.0), 0.0))

  return fn


def run_one(run: dict, dp: float, t_end: float, every: float) -> dict:
  t_wall = time.perf_counter()
  ov = overrides_for(run, dp, t_end, every)
  sc = api.build(config.load_scene(common.ZHOU_TWO_PHASE, ov))
  ph = sc.physics
  scene_probes = probes.from_config(sc.spec, ph)
  fns = {"P": scene_probes["P"], "front": scene_probes["front"],
         "rho_err_water": density_error(ph, WATER)}
  if ph.two_phase:
    fns["rho_err_air"] = density_error(ph, AIR)
  search = search_for(sc)
  rows, last = [], {"t": 0.0, "state": sc.state}

  def on_output(t, state, values):
    rows.append((t, values))
    last["t"], last["state"] = t, state

  runner = runner_for(search, sc.limits, sc.spec.time.chunk, ph)
  diag = None
  try:
    api.simulate(sc, t_end, probes=fns, on_output=on_output, runner=runner, search=search)
  except health.SimulationUnstable as err:
    diag = err.diagnostic
  mix = mixing.mixing_index_of(last["state"], ph, search)
  if diag is not None:   # which kind of particle failed (of the ids the diagnostic lists)
    ids = np.asarray(diag["particles"], int)
    kind, phase = np.asarray(sc.state.kind)[ids], np.asarray(sc.state.phase)[ids]
    diag["failed_listed"] = {"water": int(np.sum((kind == FLUID) & (phase == WATER))),
                             "air": int(np.sum((kind == FLUID) & (phase == AIR))),
                             "wall": int(np.sum(kind != FLUID))}
  t = np.asarray([r[0] for r in rows])
  series = {k: np.asarray([r[1][k] for r in rows]) for k in fns}
  st = runner.stats
  out = {
      "name": run["name"], "group": run["group"], "overrides": run["overrides"],
      "config_overrides": ov, "particles": counts(sc.state),
      "reached_t_end": diag is None, "t_reached_s": float(last["t"]),
      "diagnostic": diag,
      "pressure_noise_Pa": pressure_noise(series["P"], every) if t.size else None,
      "p_max_Pa": float(series["P"].max()) if t.size else None,
      "impact_time_s": _impact_time(t, series["P"]),
      "pressure_noise_after_impact_Pa": _noise_after_impact(t, series["P"], every),
      "front_end_m": float(series["front"][-1]) if t.size else None,
      "mixing_at_s": float(last["t"]),
      "mixing": {"air": float(mix.air), "water": float(mix.water),
                 "combined": float(mix.combined)},
      "rho_err_max": {"water": float(series["rho_err_water"].max()) if t.size else None,
                      "air": (float(series["rho_err_air"].max())
                              if ph.two_phase and t.size else None)},
      "steps": st.steps, "compile_s": st.compile_s, "run_s": st.run_s,
      "reallocations": st.reallocations, "wall_s": time.perf_counter() - t_wall,
      "series": {"t": [round(float(v), 6) for v in t],
                 "P": [round(float(v), 2) for v in series["P"]],
                 "front": [round(float(v), 4) for v in series["front"]]},
  }
  return out


def _line(r: dict) -> str:
  if r["reached_t_end"]:
    status = "ok"
  else:
    d = r["diagnostic"]
    status = f"FAIL t={d['time']:.4g}s step {d['step']}: {d['cause']}"
  noise = r["pressure_noise_Pa"]
  noise = f"{noise:8.1f}" if noise is not None else "       -"
  err = r["rho_err_max"]
  air = f"{err['air']:.3f}" if err["air"] is not None else "  -  "
  water = f"{err['water']:.4f}" if err["water"] is not None else "  -  "
  return (f"{r['name']:<42} {status:<52} noise {noise} Pa  mix {r['mixing']['combined']:.4f}"
          f"  rho_err w {water} a {air}  {r['steps']:6d} steps {r['wall_s']:6.1f} s")


def figure(payload: dict, path: str) -> None:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  runs = payload["runs"]
  t_end = payload["t_end_s"]
  by = {r["name"]: r for r in runs}
  rows = [("two-phase", f) for f in FORMS] + [("single-phase", f) for f in FORMS]
  if any(r["group"] == "cfl sweep, gas_alpha 0" for r in runs):
    rows.insert(1, ("two-phase uncorrected", "interface"))
  cfls = sorted({r["overrides"]["time.cfl"] for r in runs if "time.cfl" in r["overrides"]})
  fig = plt.figure(figsize=(15, 4.2 + 0.45 * len(rows)))
  ax = fig.add_axes([0.11, 0.42, 0.37, 0.5])
  frac = np.full((len(rows), len(cfls)), np.nan)
  for i, (phase, form) in enumerate(rows):
    for j, cfl in enumerate(cfls):
      r = by.get(f"{phase}/{form}/cfl={cfl:g}")
      if r is None and phase == "two-phase uncorrected" and cfl == BASE["time.cfl"]:
        r = by.get("gas_alpha=0 (uncorrected)")
      if r is None:
        ax.text(j, i, "-", ha="center", va="center", fontsize=7.5)
        continue
      frac[i, j] = 1.0 if r["reached_t_end"] else r["diagnostic"]["time"] / t_end
      if r["reached_t_end"]:
        noise = r["pressure_noise_Pa"]
        text = "ok" + (f"\nnoise {noise / 1e3:.2f} kPa" if noise is not None else "")
      else:
        d = r["diagnostic"]
        short = {health.DENSITY: "DENSITY", health.OUTSIDE: "OUTSIDE",
                 health.NONFINITE: "NaN", health.DT_COLLAPSE: "DT"}
        cause = "+".join(v for k, v in short.items() if d["cause_bits"] & k)
        text = f"fail {d['time']:.3g} s\n{cause}"
      ax.text(j, i, text, ha="center", va="center", fontsize=7.5)
  ax.imshow(frac, cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
  ax.set_xticks(range(len(cfls)), [f"{c:g}" for c in cfls])
  ax.set_yticks(range(len(rows)), [f"{p}\n{f}" for p, f in rows], fontsize=8)
  ax.set_xlabel("cfl")
  ax.set_title(f"cfl sweep: fraction of t_end = {t_end:g} s reached "
               f"(dp = {payload['dp_m']:g} m)", fontsize=9)

  tab = fig.add_axes([0.52, 0.42, 0.46, 0.5])
  tab.axis("off")
  table_runs = [by.get("two-phase/interface/cfl=0.2")] + \
      [r for r in runs if r["group"] == "one factor"] + \
      [by.get("two-phase/printed/cfl=0.2"), by.get("single-phase/interface/cfl=0.2")]
  labels = ["base (corrected 2-phase)"] + [r["name"] for r in runs
                                            if r["group"] == "one factor"] + \
      ["pressure_form=printed", "single-phase"]
  cells, colours = [], []
  for label, r in zip(labels, table_runs):
    if r is None:
      continue
    ok = r["reached_t_end"]
    e = r["rho_err_max"]
    fmt = lambda v, f: "-" if v is None else format(v, f)
    cells.append([label, "ok" if ok else f"fail {r['diagnostic']['time']:.3g} s",
                  fmt(r["pressure_noise_Pa"] and r["pressure_noise_Pa"] / 1e3, ".2f"),
                  fmt(r["mixing"]["combined"], ".4f"), fmt(r["mixing"]["air"], ".4f"),
                  fmt(e["water"], ".4f"), fmt(e["air"], ".3f"),
                  fmt(r.get("impact_time_s"), ".3f"), f"{r['wall_s']:.0f}"])
    colours.append(["w", "#b7e1a1" if ok else "#f4a6a6"] + ["w"] * 7)
  t = tab.table(cellText=cells, cellColours=colours, loc="upper center",
                colLabels=["run (cfl 0.2)", "t_end?", "noise P\n[kPa]", "mixing\ncombined",
                           "mixing\nair", "rho error\nwater", "rho error\nair",
                           "impact\nat P [s]", "wall\n[s]"])
  t.auto_set_font_size(False)
  t.set_fontsize(7.5)
  t.scale(1.0, 1.9)
  t.auto_set_column_width(list(range(9)))
  tab.set_title("one factor at a time from the base (rho error: max |rho/rho0 - 1| "
                "over the output instants)", fontsize=9)

  ax2 = fig.add_axes([0.11, 0.07, 0.37, 0.22])
  sweep = [r for r in runs if r["group"] == "cfl sweep" and r["name"].startswith("two-phase")]
  for form, marker in zip(FORMS, "os"):
    pts = [(r["overrides"]["time.cfl"], r["pressure_noise_Pa"] / 1e3) for r in sweep
           if r["overrides"]["physics.pressure_form"] == form and r["reached_t_end"]
           and r["pressure_noise_Pa"] is not None]
    if pts:
      ax2.plot(*zip(*pts), marker=marker, label=f"two-phase {form}")
  sweep1 = [r for r in runs if r["group"] == "cfl sweep" and r["name"].startswith("single")]
  for form, marker in zip(FORMS, "^v"):
    pts = [(r["overrides"]["time.cfl"], r["pressure_noise_Pa"] / 1e3) for r in sweep1
           if r["overrides"]["physics.pressure_form"] == form and r["reached_t_end"]
           and r["pressure_noise_Pa"] is not None]
    if pts:
      ax2.plot(*zip(*pts), marker=marker, ls="--", label=f"single-phase {form}")
  ax2.set_xlabel("cfl")
  ax2.set_ylabel("noise at P [kPa]")
  ax2.set_yscale("log")
  ax2.legend(fontsize=7)
  ax2.set_title("pressure noise of the runs that reached t_end", fontsize=9)
  ax3 = fig.add_axes([0.56, 0.07, 0.41, 0.27])
  top = 0.0
  for name, label in (("two-phase/interface/cfl=0.2", "base (gas_alpha 0.5)"),
                      ("gas_alpha=0 (uncorrected)", "gas_alpha 0"),
                      ("delta=0", "delta 0"), ("visc_alpha=0.01", "visc_alpha 0.01"),
                      ("float64", "float64")):
    r = by.get(name)
    if r is None or "series" not in r or not r["series"]["t"]:
      continue
    p = np.asarray(r["series"]["P"]) / 1e3
    top = max(top, float(p.max()))
    ax3.plot(r["series"]["t"], p, lw=0.9, label=label)
  r = by.get("single-phase/interface/cfl=0.2")
  if r is not None and "series" in r and r["series"]["t"]:
    p = np.asarray(r["series"]["P"]) / 1e3
    ax3.plot(r["series"]["t"], p, color="0.6", lw=0.7, zorder=0,
             label=f"single-phase (peak {p.max():.0f} kPa, clipped)")
  if top > 0:
    ax3.set_ylim(-0.3 * top, 1.3 * top)
  ax3.set_xlabel("t [s]")
  ax3.set_ylabel("P [kPa]")
  ax3.legend(fontsize=6.5, ncol=2, loc="upper left")
  ax3.set_title("pressure at P, cfl 0.2, two-phase unless noted", fontsize=9)
  fig.savefig(path, dpi=120)
  plt.close(fig)


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  ap.add_argument("--dp", type=float, default=0.06)
  ap.add_argument("--t-end", type=float, default=1.0)
  ap.add_argument("--every", type=float, default=0.005, help="probe interval [s]")
  ap.add_argument("--only", help="comma-separated substrings of run names to keep")
  ap.add_argument("--extended", action="store_true",
                  help="also cfl 0.3, and the uncorrected two-phase model at cfl >= 0.3")
  ap.add_argument("--suite", default="stability", help="result file prefix")
  ap.add_argument("--figure-only", metavar="JSON", help="redraw the PNG of a result file")
  args = ap.parse_args(argv)
  if args.figure_only:
    with open(args.figure_only) as f:
      payload = json.load(f)
    png = os.path.splitext(args.figure_only)[0] + ".png"
    figure(payload, png)
    print(f"wrote {png}")
    return 0
  runs = grid(args.extended)
  if args.only and args.suite == "stability":
    args.suite = "stability-partial"    # a subset must not overwrite the full map
  if args.only:
    keys = [k.strip() for k in args.only.split(",") if k.strip()]
    runs = [r for r in runs if any(k in r["name"] for k in keys)]
  payload = {"machine": common.machine(), "dp_m": args.dp, "t_end_s": args.t_end,
             "every_s": args.every, "noise_window_s": NOISE_WINDOW, "base": BASE,
             "runs": []}
  t0 = time.perf_counter()
  path = None
  for k, run in enumerate(runs):
    r = run_one(run, args.dp, args.t_end, args.every)
    payload["runs"].append(r)
    payload["total_wall_s"] = time.perf_counter() - t0
    path = common.write_result(args.suite, payload)
    print(f"[{k + 1}/{len(runs)}] {_line(r)}", flush=True)
  png = os.path.splitext(path)[0] + ".png"
  figure(payload, png)
  print(f"wrote {path} and {png} in {time.perf_counter() - t0:.0f} s")
  return 0


if __name__ == "__main__":
  sys.exit(main())
