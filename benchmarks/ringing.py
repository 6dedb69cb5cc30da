"""What P does after the plunging wave: the late oscillation and what it costs the RMSE.

    python -m benchmarks.ringing RUN_DIR [RUN_DIR ...]

For each Zhou run directory (probes.csv, snapshots): the standard deviation of p* at P and
at P060 and the frequency of the largest peak of its spectrum (Hann window, above 4 Hz)
before (1.0-1.42 s) and after (1.43 s to the end) the plunging wave's return; the RMSE of
p* against Buchner's P1 over t* in [2.2, 5.8] and [5.8, 7], raw and after a moving mean
of 0.05 s (which removes what rings above about 20 Hz); and, from 1.35 s on, the gauge
pressure p* of the entrapped air (``mixing.entrapped_air``: water above
and below it in its column), mean and largest, per snapshot, against the ambient air
(the median over the air above 0.9 m). docs/validation.md, "What rings at P after t* 5.8",
reads it.
"""
from __future__ import annotations

import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from sph2p_jax.io import data, output, spec as spec_mod  # noqa: E402
from sph2p_jax.measure import metrics, mixing  # noqa: E402
from sph2p_jax.physics.state import AIR, FLUID  # noqa: E402

SCALE = data.RHO_WATER * data.G * data.H_COLUMN          # p* = p / SCALE
RETURN_S = 1.43                                           # the plunging wave's return at P


def spectrum_peak(t, p, lo, hi, f_min=4.0):
  """(std of p over [lo, hi] s, frequency [Hz] of the largest peak above f_min)."""
  m = (t >= lo) & (t <= hi)
  x = p[m] - p[m].mean()
  dt = float(np.median(np.diff(t[m])))
  f = np.fft.rfftfreq(8192, dt)
  amp = np.abs(np.fft.rfft(x * np.hanning(len(x)), 8192))
  sel = f > f_min
  return float(p[m].std()), float(f[sel][np.argmax(amp[sel])])


def moving_mean(p, n):
  return p if n <= 1 else np.convolve(p, np.ones(n) / n, mode="same")


def entrapped_air_pressure(snap, dp, ambient_above=0.9):
  """(mean, largest) gauge p* of the entrapped air of a snapshot, (nan, nan) if none."""
  x, p = np.asarray(snap["position"], float), np.asarray(snap["pressure"], float)
  inside = mixing.entrapped_air(snap["position"], snap["phase"], snap["kind"], dp)
  air = (np.asarray(snap["kind"]) == FLUID) & (np.asarray(snap["phase"]) == AIR)
  top = air & (x[:, -1] > ambient_above)
  amb = float(np.median(p[top])) if top.any() else 0.0
  if not inside.any():
    return float("nan"), float("nan")
  return (float(p[inside].mean() - amb) / SCALE, float(p[inside].max() - amb) / SCALE)


def report(run_dir):
  spec = spec_mod.load_stored(os.path.join(run_dir, output.CONFIG))
  pr = output.read_probes(run_dir)
  t = np.asarray(pr["t"], float)
  ref = data.load("buchner-P1")
  rt, rp = data.nondimensional_time(ref.t), np.asarray(ref.value) / SCALE
  print(f"{os.path.basename(os.path.normpath(run_dir))} (dp {spec.scene.dp}, "
        f"{'two' if spec.scene.air else 'single'}-phase)")
  for name in ("P", "P060"):
    if name not in pr:
      continue
    p = np.asarray(pr[name], float) / SCALE
    before = spectrum_peak(t, p, 1.0, RETURN_S - 0.01)
    after = spectrum_peak(t, p, RETURN_S, t[-1])
    print(f"  {name}: std {before[0]:.3f} ({before[1]:.1f} Hz) before {RETURN_S} s, "
          f"{after[0]:.3f} ({after[1]:.1f} Hz) after")
  p = np.asarray(pr["P"], float) / SCALE
  ts = data.nondimensional_time(t)
  for label, n in (("raw", 1), ("0.05 s mean", int(round(0.05 / np.median(np.diff(t)))))):
    q = moving_mean(p, n)
    e = [metrics.rmse_against(ts, q, rt, rp, w) for w in ((2.2, 5.8), (5.8, 7.0), (2.2, 7.0))]
    print(f"  RMSE of p* at P, {label}: [2.2, 5.8] {e[0]:.3f}, [5.8, 7] {e[1]:.3f}, "
          f"[2.2, 7] {e[2]:.3f}")
  if spec.scene.air:
    for _, path in output.snapshot_files(run_dir):
      snap = output.read_snapshot(path)
      if snap["time"] < 1.35 - 1e-9:
        continue
      mean, top = entrapped_air_pressure(snap, spec.scene.dp)
      print(f"  t {snap['time']:.2f} s (t* {data.nondimensional_time(snap['time']):.2f}): "
            f"P {np.interp(snap['time'], t, p):.3f}, entrapped air p* mean {mean:.3f}, "
            f"largest {top:.3f}")


def main(argv=None) -> int:
  import argparse
  ap = argparse.ArgumentParser(prog="python -m benchmarks.ringing", description=__doc__,
                               formatter_class=argparse.RawDescriptionHelpFormatter)
  ap.add_argument("run_dirs", nargs="+", metavar="RUN_DIR",
                  help="a Zhou run directory (probes.csv, config.toml, snapshots/)")
  args = ap.parse_args(argv)
  missing = [d for d in args.run_dirs if not os.path.isfile(os.path.join(d, output.CONFIG))]
  if missing:
    ap.error(f"not a run directory (no {output.CONFIG}): {', '.join(missing)}")
  for d in args.run_dirs:
    report(d)
  return 0


if __name__ == "__main__":
  sys.exit(main())
