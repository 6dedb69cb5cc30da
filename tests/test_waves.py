"""measure/waves.py: a wavemaker run's waves against linear theory, as `python -m sph2p_jax
metrics DIR` prints them and `plot DIR` draws them (the run itself: tests/test_integrator.py,
test_a_sinusoidal_paddle_makes_the_waves_of_linear_wavemaker_theory)."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

from sph2p_jax import cli, plots
from sph2p_jax.io import config, output
from sph2p_jax.measure import metrics, waves
from helpers import write_run_dir

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run_dir(path, steps=10):
  """A run directory of configs/piston_waves.toml whose gauges hold the theory's wave
  (height H, the paddle's period, travelling at the phase speed, a second harmonic of
  a tenth of it) from a second after the group velocity's front, still water before."""
  cfg = config.load_scene(os.path.join(ROOT, "configs", "piston_waves.toml"))
  th = metrics.piston_waves(0.08, 1.2, 0.3)
  t = np.arange(1, 1001) * 0.01
  omega = 2 * math.pi / 1.2
  cols = {}
  for g in cfg["probes"]["level"]:
    x = g["x"] - 0.13
    wave = (0.5 * th["H"] * np.cos(omega * (t - x / th["c"]))
            + 0.05 * th["H"] * np.cos(2 * omega * (t - x / th["c"])))
    cols[g["name"]] = np.where(t > x / th["cg"] + 1.0, 0.3 + wave, 0.3)
  write_run_dir(path, config.to_toml(cfg), t, cols,
                {"status": "completed", "steps": steps, "run_s": 1.0, "particles": {"total": 100}})
  return th


def test_a_run_s_gauges_read_the_theory_s_wave_back(tmp_path):
  """run_waves on the theory's own wave: each gauge reads H1 / H = 1 and H2 / H1 = 0.1,
  over whole periods from two periods after the group velocity's front until the long
  wave of the paddle's start is back from the far wall (at sqrt(g d)); the table's row."""
  th = _run_dir(tmp_path / "w")
  r = waves.run_waves(str(tmp_path / "w"))
  assert (r["stroke"], r["period"], r["depth"]) == pytest.approx((0.08, 1.2, 0.3))
  assert [round(g["x_from_paddle"], 6) for g in r["gauges"].values()] == [1.0, 2.0, 3.0]
  for name, g in r["gauges"].items():
    x = g["x_from_paddle"]
    assert g["window"][0] == pytest.approx(x / th["cg"] + 2.4)
    assert g["window"][1] == pytest.approx(min(10.0, (7.87 + 7.87 - x) / math.sqrt(9.81 * 0.3)))
    assert g["H1"] / th["H"] == pytest.approx(1.0, abs=1e-9), name
    assert g["H2"] / g["H1"] == pytest.approx(0.1, abs=1e-9), name
  assert [g["periods"] for g in r["gauges"].values()] == [4, 3, 1]
  lines = waves.table([r])
  assert lines[0].startswith("| run | H theory [m] (H / L) | W1: H1 / crest-trough over H")
  assert lines[2].startswith("| w: dp 0.02, S 0.08 m, paddle 0.08 m (gauges 1.00 / 2.00 / "
                             "3.00 m out) | 0.0832 (0.047) | 1.000 / ")
  assert lines[2].endswith("| 100, 10, 1 s |")


def test_metrics_and_plot_of_a_wavemaker_run(tmp_path, capsys):
  """`metrics DIR` prints the waves' table for wavemaker runs, refuses to mix them with
  other runs, and says which gauge a run too short leaves without a whole period; `plot
  DIR` draws figures/waves.png."""
  _run_dir(tmp_path / "a")
  _run_dir(tmp_path / "b", steps=20)
  assert cli.main(["metrics", str(tmp_path / "a"), str(tmp_path / "b")]) == 0
  out = capsys.readouterr().out.splitlines()
  assert len(out) == 4 and out[2].startswith("| a: ") and out[3].startswith("| b: ")
  zhou = config.load_scene(os.path.join(ROOT, "configs", "zhou1999_single_phase.toml"))
  os.makedirs(tmp_path / "z")
  (tmp_path / "z" / "config.toml").write_text(config.to_toml(zhou))
  (tmp_path / "z" / "probes.csv").write_text("t,P\n0.01,0.0\n")
  assert cli.main(["metrics", str(tmp_path / "a"), str(tmp_path / "z")]) == 2
  assert "mix scenes of different tables" in capsys.readouterr().err
  text = (tmp_path / "a" / "probes.csv").read_text().splitlines()
  (tmp_path / "a" / "probes.csv").write_text("\n".join(text[:601]) + "\n")   # to 6.0 s
  assert cli.main(["metrics", str(tmp_path / "a")]) == 2
  assert capsys.readouterr().err.startswith(
      "error: gauge W3, 3.00 m from the paddle: its waves are read from 5.09 s (two periods "
      "after the theory's front) to 6.00 s, less than a period of 1.2 s: run the scene "
      "longer (time.t_end)")
  path = plots.waves([(str(tmp_path / "b"), output.read_run(str(tmp_path / "b")))],
                     str(tmp_path / "waves.png"))
  assert os.path.getsize(path) > 0
  with pytest.raises(ValueError, match="no wavemaker paddle"):
    waves.run_waves(str(tmp_path / "z"))
