"""Issue 16's twin experiment: does a fit of gas_alpha converge through an impact?

The two-phase Zhou scene at dp = 0.08 to 1.3 s; the truth is its own probe P at
gas_alpha = 0.5; the loss window 0.4-1.3 s (the coarse impact comes after 0.85 s).

    python -m benchmarks.calibration_twin landscape OUT.json     # 21 gas_alpha, one vmap
    python -m benchmarks.calibration_twin fit START OUT.json [LANDSCAPE.json]
    python -m benchmarks.calibration_twin zoom OUT.json LANDSCAPE.json
    python -m benchmarks.calibration_twin zoom2 DELTA0 OUT.json [ALPHA0 [KEY=VALUE ...]]
                                                     # gas_alpha and delta
    python -m benchmarks.calibration_twin ensemble OUT.json [A1,A2,... [MEMBERS [SIGMA]]]
                                                     # the gradient over perturbed starts
    python -m benchmarks.calibration_twin figure DIR             # DIR/*.json -> DIR/twin.png

`landscape` scores the same 21 series (gas_alpha 0, 0.05, ..., 1) on raw samples and on
moving averages of 0.01, 0.02, 0.05 and 0.1 s of both signals (`smoothed_loss`); `fit`
runs calibrate.staged_fit (Adam, lr 0.2, 10 iterations) from START, with LANDSCAPE.json's
raw losses at 0, 0.15, ..., 0.9 as its coarse stage when given. Each process builds its
own scene and truth. The fits with a smoothed loss (commit 29fc20b, reverted after this
study) are in the results as partial logs.
"""
from __future__ import annotations

import glob
import json
import os
import sys
import time

import numpy as np

# the twin's results (docs/calibration.md) ran the paper's Verlet with unbounded walls,
# the defaults until 2026-12-25: pinned, so that a re-run measures the same thing
SETS = ["scene.dp=0.08", "time.t_end=1.3", "physics.gas_alpha=0.5", 'time.scheme="verlet"',
        'walls.confine="none"']
TRUTH, WINDOW = 0.5, (0.4, 1.3)
WIDTHS = (0.0, 0.01, 0.02, 0.05, 0.1)


def _problem(extra=()):
  """The scene (SETS, then ``extra`` KEY=VALUE settings) and its truth series."""
  from sph2p_jax import calibrate
  from sph2p_jax.io import config
  cfg = config.load_scene("configs/zhou1999_two_phase.toml", SETS + list(extra))
  pb = calibrate.Problem(cfg, "P", [0.1, 0.2, 1.3], [0.0, 0.0, 0.0], None, ("gas_alpha",))
  _, series, _ = pb.landscape([[TRUTH]])
  return pb, series[0]


def smoothed_loss(times, series, truth, width, window, scale):
  """The loss of calibrate.Problem (mean squared misfit in units of rho g H at the output
  instants in the window) with both series replaced by moving averages of ``width``
  seconds (the mean of the linear interpolant at 2 ceil(width / every) + 1 points), the
  instants whose average would leave the run dropped: the smoothed loss that was tried
  (commit 29fc20b) and dropped (docs/calibration.md)."""
  times = np.asarray(times)
  every = times[1] - times[0]
  half, slack = width / 2, 1e-9 * times[-1]
  t = times[(times >= max(window[0], times[0] + half - slack))
            & (times <= min(window[1], times[-1] - half + slack))]
  off = np.linspace(-half, half, 2 * int(np.ceil(width / every)) + 1) if width else np.zeros(1)
  avg = lambda v: np.mean(np.interp(t[:, None] + off[None, :], times, v), axis=1)
  return float(np.mean(((avg(series) - avg(truth)) / scale) ** 2))


def landscape(path):
  t0 = time.time()
  pb, truth = _problem()
  grid = np.round(np.arange(0.0, 1.0001, 0.05), 3)
  _, series, how = pb.landscape(grid[:, None])
  out = {"sets": SETS, "truth_gas_alpha": TRUTH, "window": WINDOW, "grid": grid.tolist(),
         "how": how, "losses": {}}
  for width in WIDTHS:
    out["losses"][str(width)] = [smoothed_loss(pb.times, v, truth, width, WINDOW, pb.scale)
                                 if np.isfinite(v).all() else None for v in series]
  out["wall_s"] = time.time() - t0
  json.dump(out, open(path, "w"), indent=1)


def coarse_stage(path):
  """(candidates [7, 1], raw losses [7]) of a landscape.json at every third grid point
  (0, 0.15, ..., 0.9: the truth 0.5 not among them): the coarse stage of `fit` and `zoom`."""
  d = json.load(open(path))
  keep = [i for i in range(len(d["grid"])) if i % 3 == 0]
  return (np.array([[d["grid"][i]] for i in keep]),
          np.array([d["losses"]["0.0"][i] for i in keep], float))


def fit(start, path, coarse=None):
  """coarse: a landscape.json whose raw losses at every third grid point (0, 0.15, ...,
  0.9: the truth not among them) are the landscape stage of staged_fit."""
  from sph2p_jax import calibrate
  t0 = time.time()
  pb, truth = _problem()
  pb.set_reference(pb.times, truth, WINDOW)
  land = coarse_stage(coarse) if coarse else None
  res = calibrate.staged_fit(pb, {"gas_alpha": start}, iters=10, lr=0.2, landscape=land,
                             log=lambda m: print(m, flush=True))
  json.dump({"sets": SETS, "smooth": 0.0, "start": start, "coarse": coarse,
             "summary": res.summary(), "history": res.history, "wall_s": time.time() - t0},
            open(path, "w"), indent=1, default=float)


def zoom(path, coarse):
  """calibrate.zoom from the coarse landscape's best point (of 0, 0.15, ..., 0.9), its
  spacing 0.15 as the first half-width, 4 levels of 5 candidates."""
  from sph2p_jax import calibrate
  t0 = time.time()
  pb, truth = _problem()
  pb.set_reference(pb.times, truth, WINDOW)
  cand, losses = coarse_stage(coarse)
  i = int(np.argmin(losses))
  centre = float(cand[i, 0])
  best, loss, rows = calibrate.zoom(pb, {"gas_alpha": centre}, {"gas_alpha": 0.15},
                                    levels=4, candidates=5, center_loss=float(losses[i]),
                                    log=lambda m: print(m, flush=True))
  json.dump({"sets": SETS, "coarse": coarse, "coarse_best": centre, "best": best,
             "best_loss": loss, "levels": rows, "wall_s": time.time() - t0},
            open(path, "w"), indent=1, default=float)


def zoom2(delta0, path, alpha0=0.25, extra=()):
  """The two-parameter fit: gas_alpha and delta (truth 0.5 and the default 0.1) from
  gas_alpha ``alpha0`` and delta ``delta0``: calibrate.staged_fit with its landscape over
  gas_alpha 0, 0.15, ..., 0.9 at delta0 (one vmap), then the zoom one parameter after
  the other (4 levels, 5 candidates a line; first half-widths 0.15 and delta0). ``extra``
  settings apply to the truth and the fit alike (a start above delta 0.1 needs
  time.verlet_steps=10: docs/stability.md)."""
  from sph2p_jax import calibrate
  from sph2p_jax.io import config
  t0 = time.time()
  _, truth = _problem(extra)
  cfg = config.load_scene("configs/zhou1999_two_phase.toml",
                          SETS + list(extra) + [f"physics.gas_alpha={alpha0}",
                                                f"physics.delta={delta0}"])
  pb = calibrate.Problem(cfg, "P", [0.1, 0.2, 1.3], [0.0, 0.0, 0.0], None,
                         ("gas_alpha", "delta"))
  pb.set_reference(pb.times, truth, WINDOW)
  cand = np.array([[a, delta0] for a in np.round(np.arange(0.0, 0.9001, 0.15), 3)])
  losses = np.asarray(pb.landscape(cand)[0], float)
  print(f"landscape at delta {delta0}: {dict(zip(cand[:, 0], losses))}", flush=True)
  res = calibrate.staged_fit(pb, {"gas_alpha": alpha0, "delta": delta0}, refine="zoom",
                             landscape=(cand, losses), levels=4,
                             log=lambda m: print(m, flush=True))
  json.dump({"sets": SETS + list(extra), "truth": {"gas_alpha": TRUTH, "delta": 0.1},
             "delta0": delta0, "alpha0": alpha0,
             "summary": res.summary(), "history": res.history, "wall_s": time.time() - t0},
            open(path, "w"), indent=1, default=float)


def ensemble(path, points=(0.45, 0.55), members=4, sigma=1e-3):
  """Issue 16's ensemble remedy, measured where the single gradient misleads: d loss /
  d theta (theta unconstrained, as history.csv) at each gas_alpha of ``points`` for
  ``members`` starts, the first the scene's own and the others its fluid particles moved
  by ``sigma`` dp of Gaussian noise per component (seeded), each a checkpointed gradient
  of one compiled function of (theta, initial positions), members one after the other
  (under a vmap jax-md's rebuild test is a select and every member would rebuild every
  step). The truth is gas_alpha 0.5, so the loss falls towards it where d L / d theta < 0
  below 0.5 and > 0 above."""
  import jax
  import jax.numpy as jnp
  from sph2p_jax import calibrate
  from sph2p_jax.numerics import compiler
  from sph2p_jax.physics.state import FLUID
  t0 = time.time()
  pb, truth = _problem()
  pb.set_reference(pb.times, truth, WINDOW)
  st0 = pb.sc.state
  dtype = st0.density.dtype

  def loss(theta, pos0):
    values, aux = pb.series(pb.physics_for(theta), st0.replace(position=pos0))
    return pb.loss_of_series(values), aux

  vg = compiler.jit(jax.value_and_grad(loss, has_aux=True))
  fluid = (np.asarray(st0.kind) == FLUID)[:, None]
  dp = pb.spec.scene.dp
  rng = np.random.default_rng(0)
  noise = [np.zeros(st0.position.shape)] + [rng.normal(size=st0.position.shape)
                                            for _ in range(members - 1)]
  out = {"sets": SETS, "truth": TRUTH, "sigma_dp": sigma, "members": members, "points": []}
  for a in points:
    theta = jnp.asarray([calibrate.to_unconstrained("gas_alpha", a)], dtype)
    rows = []
    for k in range(members):
      t1 = time.time()
      pos = jnp.asarray(np.asarray(st0.position) + sigma * dp * noise[k] * fluid, dtype)
      (l, (ov, cause, reached)), g = vg(theta, pos)
      short = bool(pb._short(reached).any())  # some instant not reached: its value early
      rows.append({"member": k, "loss": float(l), "grad": float(g[0]),
                   "overflow": bool(ov), "cause": int(cause), "t_end": float(reached[-1]),
                   "short": short, "wall_s": time.time() - t1})
      print(f"gas_alpha {a} member {k}: loss {float(l):.6g} d L/d theta {float(g[0]):.6g} "
            f"({rows[-1]['wall_s']:.0f} s){' overflow' if ov else ''}"
            f"{' unstable' if int(cause) else ''}{' short of steps' if short else ''}",
            flush=True)
    g = np.array([r["grad"] for r in rows])
    out["points"].append({"gas_alpha": a, "members": rows, "grad_mean": float(g.mean()),
                          "grad_std": float(g.std(ddof=1)) if len(g) > 1 else None,
                          "towards_truth": int(np.sum(np.sign(g) == np.sign(a - TRUTH)))})
    json.dump(out | {"wall_s": time.time() - t0}, open(path, "w"), indent=1)


def figure(folder):
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
  land = json.load(open(os.path.join(folder, "landscape.json")))
  for width, losses in land["losses"].items():
    a.plot(land["grid"], [np.nan if x is None else x for x in losses], "o-", ms=3,
           label=f"moving average {float(width):g} s" if float(width) else "raw samples")
  a.axvline(TRUTH, color="k", lw=0.5)
  a.set(xlabel="gas_alpha", ylabel="loss", yscale="log",
        title="twin loss over gas_alpha (truth 0.5)")
  a.legend(fontsize=7)
  for path in sorted(glob.glob(os.path.join(folder, "fit_*.json"))):
    f = json.load(open(path))
    h = f["history"]
    how = f"average {f['smooth']:g} s" if f["smooth"] else "raw loss"
    start = "coarse landscape's 0.45" if f.get("coarse") else f"{f['start']:g}"
    b.plot([r["iter"] for r in h], [r["gas_alpha"] for r in h], "o-", ms=3,
           label=f"Adam from {start}, {how}")
  for path in sorted(glob.glob(os.path.join(folder, "zoom*.json"))):
    z = json.load(open(path))
    b.plot([0] + [r["level"] for r in z["levels"]],
           [z["coarse_best"]] + [r["gas_alpha"] for r in z["levels"]], "s-", ms=4, color="k",
           label="zoom from the coarse landscape's 0.45 (level)")
  b.axhspan(TRUTH * 0.95, TRUTH * 1.05, color="0.85")
  b.set(xlabel="Adam iteration (lr 0.2) / zoom level", ylabel="gas_alpha",
        title="fits (grey: within 5 % of the truth)")
  b.legend(fontsize=7)
  fig.tight_layout()
  fig.savefig(os.path.join(folder, "twin.png"), dpi=110)


if __name__ == "__main__":
  mode = sys.argv[1]
  if mode == "landscape":
    landscape(sys.argv[2])
  elif mode == "fit":
    fit(float(sys.argv[2]), sys.argv[3], sys.argv[4] if len(sys.argv) > 4 else None)
  elif mode == "zoom":
    zoom(sys.argv[2], sys.argv[3])
  elif mode == "zoom2":
    zoom2(float(sys.argv[2]), sys.argv[3], float(sys.argv[4]) if len(sys.argv) > 4 else 0.25,
          sys.argv[5:])
  elif mode == "ensemble":
    pts = tuple(float(v) for v in sys.argv[3].split(",")) if len(sys.argv) > 3 else (0.45, 0.55)
    ensemble(sys.argv[2], pts, int(sys.argv[4]) if len(sys.argv) > 4 else 4,
             float(sys.argv[5]) if len(sys.argv) > 5 else 1e-3)
  elif mode == "figure":
    figure(sys.argv[2])
  else:
    sys.exit(__doc__)
