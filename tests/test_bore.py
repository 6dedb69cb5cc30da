"""measure/bore.py: a piston's bore against shallow-water theory, as `python -m sph2p_jax
metrics DIR` prints it (the run itself: tests/test_integrator.py's small flume and
docs/validation.md, "A piston's bore")."""
from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

from sph2p_jax import cli
from sph2p_jax.io import config, spec as spec_mod
from sph2p_jax.measure import bore, metrics
from helpers import write_run_dir

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "configs", "piston_bore.toml")


def _run_dir(path, level=0.36, speed=1.9, t_end=4.0):
  """A run directory of configs/piston_bore.toml whose gauges hold still water 0.3 m deep,
  then ``level`` from the instant a front running at ``speed`` from the piston's face
  (0.08 m) passes them."""
  cfg = config.load_scene(SCENE)
  t = np.arange(0, int(round(t_end / 0.01)) + 1) * 0.01
  cols = {g["name"]: np.where(t >= (g["x"] - 0.08) / speed, level, 0.3)
          for g in cfg["probes"]["level"]}
  write_run_dir(path, config.to_toml(cfg), t, cols,
                {"status": "completed", "steps": 10, "run_s": 1.0, "particles": {"total": 100}})


def test_a_bore_of_known_level_and_speed_is_read_back(tmp_path):
  """Each gauge's level behind the front and the front's speed come back to round-off
  of the 0.01 s samples; the rise, the mass across the front and the table's row follow."""
  _run_dir(tmp_path / "b")
  r = bore.run_bore(str(tmp_path / "b"))
  h1, w = metrics.bore(0.3, 0.3)
  assert (r["h1"], r["w"]) == pytest.approx((h1, w)) and r["froude"] == pytest.approx(
      0.3 / np.sqrt(9.81 * 0.3))
  for name, x in (("L2", 1.92), ("L3", 2.92), ("L4", 3.92)):
    g = r["gauges"][name]
    assert g["x_from_piston"] == pytest.approx(x)
    assert g["still"] == pytest.approx(0.3) and g["behind"] == pytest.approx(0.36)
    assert g["front"] == pytest.approx(np.ceil(x / 1.9 / 0.01 - 1e-9) * 0.01)
    assert g["window"] == pytest.approx((g["front"] + 0.3, g["front"] + 1.3))
  assert r["w_measured"] == pytest.approx(1.9, rel=0.01)
  assert r["rise"] == pytest.approx(0.06 / (h1 - 0.3))
  assert r["mass"] == pytest.approx(0.36 * (r["w_measured"] - 0.3) / (0.3 * r["w_measured"]))
  lines = bore.table([r])
  assert lines[0] == ("| run | U [m/s] (U / sqrt(g d)) | h1 theory [m] | level behind the "
                      "front at L2 / L3 / L4 [m] | rise over theory's | W theory / measured "
                      "[m/s] | mass across the front, h1 (W - U) / (d W) | particles, steps, "
                      "stepping |")
  assert lines[2].startswith(f"| b: dp 0.02 | 0.3 (0.175) | {h1:.4f} | 0.3600 / 0.3600 / "
                             "0.3600 | ")
  assert lines[2].endswith("| 100, 10, 1 s |")


def test_metrics_prints_the_bore_table_and_refuses_what_it_cannot_read(tmp_path, capsys):
  _run_dir(tmp_path / "b")
  assert cli.main(["metrics", str(tmp_path / "b")]) == 0
  out = capsys.readouterr().out.splitlines()
  assert out[0].startswith("| run | U [m/s] (U / sqrt(g d)) |") and len(out) == 3
  _run_dir(tmp_path / "short", t_end=1.5)          # L2's window cut by the run's end
  assert cli.main(["metrics", str(tmp_path / "short")]) == 2
  err = capsys.readouterr().err
  assert err == ("error: gauge L2: its level behind the front is read from 1.32 s to 1.50 s "
                 "(the run's end or the far wall's echo), under 0.3 s: run the scene longer "
                 "or read a gauge nearer the piston\n")
  _run_dir(tmp_path / "none", t_end=0.8)           # the front never reaches L2
  assert cli.main(["metrics", str(tmp_path / "none")]) == 2
  err = capsys.readouterr().err
  assert err == ("error: gauge L2, 1.92 m from the piston: the front (the theory's at 0.99 "
                 "s) never reaches it: run the scene longer (time.t_end)\n")
  assert len(err.splitlines()) == 1


def test_the_piston_is_a_block_moving_along_x_alone():
  spec = spec_mod.load(SCENE)
  assert bore.piston(spec) is spec.scene.moving[0]
  lifted = dataclasses.replace(spec.scene.moving[0], velocity=(0.0, 0.3))   # a gate
  scene = dataclasses.replace(spec.scene, moving=(lifted,))
  assert bore.piston(dataclasses.replace(spec, scene=scene)) is None
