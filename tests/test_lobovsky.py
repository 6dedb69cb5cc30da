"""measure/lobovsky.py: a run of Zhou's shape against Lobovsky et al. (2014)'s wall sensors
by similarity, as `python -m sph2p_jax metrics DIR` prints it and `plot DIR` draws it."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

from sph2p_jax import cli, plots
from sph2p_jax.io import config, data, output, spec as spec_mod
from sph2p_jax.measure import lobovsky
from helpers import write_run_dir

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LOBOVSKY = os.path.join(ROOT, "configs", "lobovsky2014.toml")
ZHOU = os.path.join(ROOT, "configs", "zhou1999_single_phase.toml")


def _run_dir(path, scene, offset=0.0):
  """A run directory of ``scene`` whose probes at Lobovsky's sensor heights over H read
  his binned series (p* + ``offset``) at the scene's own scale, sampled every 0.005 t*
  to t* 7.1 and at the series' own instants."""
  cfg = config.load_scene(scene)
  spec = spec_mod.of(cfg)
  h = lobovsky.geometry(spec)
  sensors = lobovsky.sensor_probes(spec, h)
  t_star = np.unique(np.concatenate([np.arange(0, 1421) * 0.005]
                                    + [lobovsky.reference(n)[0] for n in sensors]))
  cols = {}
  for name, probe in sensors.items():
    rt, rp = lobovsky.reference(name)
    cols[probe] = (np.interp(t_star, rt, rp) + offset) * data.RHO_WATER * data.G * h
  write_run_dir(path, config.to_toml(cfg), t_star * math.sqrt(h / data.G), cols,
                {"status": "completed", "steps": 10, "run_s": 1.0})
  return h


def test_the_shipped_sensors_read_as_the_paper_reports_them():
  """The three series in t* and p* (H = 0.3 m): the water reaches 3 mm at t* 2.43, 30 mm
  at 2.52 and 80 mm at 2.77; the plateau (t* 3.5-5.5) reads 0.59 / 0.59 / 0.52 and the
  second peak comes at t* 5.95-5.99."""
  s4 = data.load("lobovsky-S4")
  assert data.column_height("lobovsky-S4") == 0.3 and data.column_height("buchner-P1") == 0.6
  assert s4.t[0] == pytest.approx(0.086 * math.sqrt(0.3 / 9.81))
  assert s4.value[0] == pytest.approx(0.003 * 1000 * 9.81 * 0.3)
  m = lobovsky.experiment()
  assert [round(m[n]["impact_t_star"], 3) for n in m] == [2.427, 2.524, 2.774]
  assert [round(m[n]["plateau_p_star"], 2) for n in m] == [0.59, 0.59, 0.52]
  assert [round(m[n]["second_peak_t_star"], 2) for n in m] == [5.97, 5.95, 5.99]
  assert all(m[n]["rmse_p_star_2.2_7"] is None for n in m)
  t, p = lobovsky.reference("lobovsky-S1")        # the impact's vertical run, binned
  assert np.all(np.diff(t) > 0) and t.size < data.load("lobovsky-S1").t.size


def test_the_shape_and_the_probes_by_similarity():
  """The Lobovsky scene (H 0.3 m) and the Zhou scenes (H 0.6 m) are of the shape; their
  probes at 0.01 / 0.1 / 0.267 H are Lobovsky's S1 / S3 / S4 (the Zhou scenes' P006,
  P060 and P); another scene is refused with what differs."""
  lob = spec_mod.load(LOBOVSKY, [])
  zhou = spec_mod.load(ZHOU, [])
  assert lobovsky.geometry(lob) == pytest.approx(0.3)
  assert lobovsky.geometry(zhou) == pytest.approx(0.6)
  assert lobovsky.sensor_probes(lob, 0.3) == {"lobovsky-S1": "S1", "lobovsky-S3": "S3",
                                              "lobovsky-S4": "S4"}
  assert lobovsky.sensor_probes(zhou, 0.6) == {"lobovsky-S1": "P006", "lobovsky-S3": "P060",
                                               "lobovsky-S4": "P"}
  with pytest.raises(ValueError, match=r"the tank's length is 5.500 H \(H = 0.3 m"):
    lobovsky.geometry(spec_mod.load(LOBOVSKY, ["scene.tank=[1.65, 0.6]"]))
  with pytest.raises(ValueError, match="the column's length is 1.667 H"):
    lobovsky.geometry(spec_mod.load(LOBOVSKY, ['scene.water=[{origin = [0.0, 0.0], '
                                                'size = [0.5, 0.3]}]']))
  with pytest.raises(ValueError, match="starts at"):
    lobovsky.geometry(spec_mod.load(LOBOVSKY, ['scene.water=[{origin = [0.1, 0.0], '
                                                'size = [0.6, 0.3]}]']))
  with pytest.raises(ValueError, match="has 2 water blocks"):
    lobovsky.geometry(spec_mod.load(LOBOVSKY, ['scene.water=[{origin = [0.0, 0.0], size = '
                                                '[0.6, 0.3]}, {origin = [1.0, 0.0], size = '
                                                '[0.3, 0.05]}]']))


@pytest.mark.parametrize("scene", [LOBOVSKY, ZHOU])
def test_a_run_reading_the_experiment_scores_zero_at_either_scale(tmp_path, scene):
  """A run whose probes hold Lobovsky's series (at the scene's own H: 0.3 m, or 0.6 m by
  similarity) reads his plateau, his impact (within 0.03 t*: the linear interpolation of the
  run crosses 0.1 between his samples) and an RMSE of 0; the same series 0.1 higher reads
  an RMSE of 0.1 and a plateau 0.1 higher."""
  h = _run_dir(tmp_path / "a", scene)
  _run_dir(tmp_path / "b", scene, offset=0.1)
  a, b = lobovsky.run_lobovsky(str(tmp_path / "a")), lobovsky.run_lobovsky(str(tmp_path / "b"))
  assert a["H"] == pytest.approx(h)
  exp = lobovsky.experiment()
  assert list(a["sensors"]) == list(exp)
  for name, m in a["sensors"].items():
    assert m["rmse_p_star_2.2_7"] == pytest.approx(0.0, abs=1e-9), name
    assert m["rmse_p_star_2.2_5.5"] == pytest.approx(0.0, abs=1e-9), name
    assert m["plateau_p_star"] == pytest.approx(exp[name]["plateau_p_star"], abs=0.01), name
    assert m["impact_t_star"] == pytest.approx(exp[name]["impact_t_star"], abs=0.03), name
    mb = b["sensors"][name]
    assert mb["rmse_p_star_2.2_7"] == pytest.approx(0.1, abs=1e-9), name
    assert mb["plateau_p_star"] - m["plateau_p_star"] == pytest.approx(0.1, abs=1e-9), name
  lines = lobovsky.table([a])
  assert lines[0] == "| " + " | ".join(lobovsky.TABLE_COLUMNS) + " |"
  assert lines[2].startswith("| experiment (Lobovsky et al. 2014, H = 0.3 m) | S1 (3 mm) | 2.43 |")
  assert len(lines) == 2 + 3 + 3
  assert lines[-1].endswith("| 0.000 | 0.000 |")


def test_metrics_and_plot_of_a_lobovsky_run(tmp_path, capsys):
  """`metrics DIR` prints the Lobovsky table for a run of his scene on its own, and for
  a Zhou run with --against lobovsky; refuses --against lobovsky for a scene of another
  shape and mixing tables; `plot DIR` draws figures/lobovsky.png for the scenes of the
  shape (a run of each scale on one figure)."""
  _run_dir(tmp_path / "lob", LOBOVSKY)
  _run_dir(tmp_path / "zhou", ZHOU)
  assert cli.main(["metrics", str(tmp_path / "lob")]) == 0
  out = capsys.readouterr().out.splitlines()
  assert len(out) == 8 and out[5].startswith("| lob: single-phase, H 0.3 m, dp 0.015 (H/20) "
                                             "| S1 (S1) | 2.40 | 2.67 (2.45) | 0.59 |")
  assert cli.main(["metrics", str(tmp_path / "zhou"), "--against", "lobovsky"]) == 0
  out = capsys.readouterr().out.splitlines()
  assert out[7].startswith("| zhou: single-phase, H 0.6 m, dp 0.03 (H/20) | S4 (P) | 2.77 |")
  assert cli.main(["metrics", str(tmp_path / "lob"), str(tmp_path / "zhou")]) == 2
  assert "mix scenes of different tables" in capsys.readouterr().err
  cfg = config.load_scene(os.path.join(ROOT, "configs", "piston_bore.toml"))
  os.makedirs(tmp_path / "bore")
  (tmp_path / "bore" / "config.toml").write_text(config.to_toml(cfg))
  (tmp_path / "bore" / "probes.csv").write_text("t,L2\n0.01,0.3\n")
  assert cli.main(["metrics", str(tmp_path / "bore"), "--against", "lobovsky"]) == 2
  assert capsys.readouterr().err.startswith(
      f"error: {tmp_path / 'bore'}: the water column starts at [0.08, 0.0]; Lobovsky's records' "
      "columns stand at the tank's left corner")
  assert lobovsky.sensors_of(spec_mod.of(cfg)) == {}       # plot DIR draws none for it
  assert len(lobovsky.sensors_of(spec_mod.load(ZHOU, []))) == 3
  runs = [(str(tmp_path / d), output.read_run(str(tmp_path / d))) for d in ("lob", "zhou")]
  assert os.path.getsize(plots.lobovsky(runs, str(tmp_path / "lobovsky.png"))) > 0
