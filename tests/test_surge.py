"""measure/surge.py: a column's surge front against Martin & Moyce's and Koshizuka & Oka's
records by similarity, as `python -m sph2p_jax metrics DIR` prints it and `plot DIR` draws
it."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

from sph2p_jax import cli, plots
from sph2p_jax.io import config, data, output, spec as spec_mod
from sph2p_jax.measure import surge
from helpers import write_run_dir

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "configs", "martin_moyce1952.toml")
RECORD = "martinmoyce-a2.25in"


def _run_dir(path, shift=0.0, sets=()):
  """A run directory of the Martin & Moyce scene whose front reads the 2.25 in record
  (linear between its points, from Z = 1 at T = 0) ``shift`` earlier in T, every 0.002 T."""
  cfg = config.load_scene(SCENE, list(sets))
  a = surge.column(spec_mod.of(cfg))
  rt, rz = surge.reference(RECORD)
  T = np.arange(0, 4801) * 0.002
  Z = np.interp(T + shift, np.r_[0.0, rt], np.r_[1.0, rz])
  write_run_dir(path, config.to_toml(cfg), T / math.sqrt(2 * data.G / a), {"front": Z * a},
                {"status": "completed", "steps": 10, "run_s": 1.0})
  return a


def test_the_records_read_in_T_and_Z():
  """Each record back in T = t sqrt(2g/a) and Z = z/a, as shipped; in SI at its column's
  width; Martin & Moyce's 2.25 in front runs at dZ/dT 1.70 over its second half, under
  shallow-water theory's 2."""
  for name in data.FRONT_WIDTH:
    raw = np.loadtxt(os.path.join(ROOT, "sph2p_jax", "io", "data", data.FILES[name]),
                     delimiter=",", comments="#", skiprows=6)
    T, Z = surge.reference(name)
    np.testing.assert_allclose(T, raw[:, 0], rtol=1e-12)
    np.testing.assert_allclose(Z, raw[:, 1], rtol=1e-12)
  ko = data.load("koshizukaoka")
  assert ko.unit == "m" and ko.value[0] == pytest.approx(0.146)
  assert ko.t[-1] == pytest.approx(3.096 / math.sqrt(2 * 9.81 / 0.146))
  rt, rz = surge.reference(RECORD)
  late = rt >= rt[0] + 0.5 * (rt[-1] - rt[0])
  assert np.polyfit(rt[late], rz[late], 1)[0] == pytest.approx(1.70, abs=0.01)
  assert surge.RITTER_SPEED == pytest.approx(2.0)


def test_the_column_of_a_scene():
  """The Martin & Moyce scene's column is 2.25 in wide; a column of another aspect, not at
  the corner, or a scene without a front probe are refused with what differs."""
  assert surge.column(spec_mod.load(SCENE, [])) == pytest.approx(0.05715)
  with pytest.raises(ValueError, match="0.500 times as high as wide"):
    surge.column(spec_mod.load(os.path.join(ROOT, "configs", "zhou1999_single_phase.toml"), []))
  with pytest.raises(ValueError, match="starts at"):
    surge.column(spec_mod.load(SCENE, ['scene.water=[{origin = [0.1, 0.0], '
                                       'size = [0.05715, 0.1143]}]']))
  with pytest.raises(ValueError, match="no front probe"):
    surge.column(spec_mod.load(SCENE, ["probes.front=[]"]))
  # 3-D: the records' column spans the tank's width (a column in a corner of a wider tank
  # was scored against them; its front is another flow)
  three_d = ["scene.dim=3", "scene.dp=0.02", "scene.tank=[0.4, 0.1, 0.2]",
             "scene.gravity=[0.0, 0.0, -9.81]",
             "probes.pressure=[]", "probes.level=[]"]
  wide = spec_mod.load(SCENE, three_d + ['scene.water=[{origin = [0.0, 0.0, 0.0], '
                                         'size = [0.05715, 0.1, 0.1143]}]'])
  assert surge.column(wide) == pytest.approx(0.05715)
  with pytest.raises(ValueError, match="is 0.06 m wide in a tank 0.1 m wide"):
    surge.column(spec_mod.load(SCENE, three_d + ['scene.water=[{origin = [0.0, 0.0, 0.0], '
                                                 'size = [0.05715, 0.06, 0.1143]}]']))


def test_front_metrics_of_a_known_front():
  """The record's own front, sampled every 0.002 T, scores 0 (RMSE, mean difference, lag:
  within what the sampling gives) and its slope; the same front 0.2 earlier in T reads a
  lag of +0.2, runs ahead, and delayed by it scores 0; a front stopped by the far wall
  compares only the points before it comes within a of the wall, and one the probe loses
  (falling back by a) only those before."""
  rt, rz = surge.reference(RECORD)
  T = np.arange(0, 4801) * 0.002
  front = lambda s: np.interp(T + s, np.r_[0.0, rt], np.r_[1.0, rz])
  m = surge.front_metrics(T, front(0.0), rt, rz)
  assert m["points"] == 15
  assert m["rmse_Z"] == pytest.approx(0.0, abs=1e-3)    # the record between 0.002 T samples
  assert m["mean_dZ"] == pytest.approx(0.0, abs=1e-3)
  assert m["lag_T"] == pytest.approx(0.0, abs=0.002)
  assert m["slope_run"] == pytest.approx(m["slope_record"], abs=0.05)
  m = surge.front_metrics(T, front(0.2), rt, rz)
  assert m["lag_T"] == pytest.approx(0.2, abs=0.002)
  assert m["mean_dZ"] > 0.2
  assert m["rmse_Z"] > 0.2 and m["rmse_Z_delayed"] == pytest.approx(0.0, abs=0.01)
  m = surge.front_metrics(T, np.minimum(front(0.0), 9.5), rt, rz, reach=9.5)
  assert m["points"] == int(np.sum(rz < 9.5)) and m["lost_T"] is None
  lost = front(0.0)
  lost[T > 6.0] = 0.2 * lost[T > 6.0]        # the probe loses a layer too thin for it
  m = surge.front_metrics(T, lost, rt, rz)
  assert m["lost_T"] == pytest.approx(6.002) and m["points"] == int(np.sum(rt <= 6.002))
  assert m["rmse_Z"] == pytest.approx(0.0, abs=1e-3)
  assert surge.front_metrics(T[:100], front(0.0)[:100], rt, rz)["rmse_Z"] is None


def test_metrics_and_plot_of_a_surge_run(tmp_path, capsys):
  """`metrics DIR` prints the surge table for a run of a column twice as high as wide (a
  row a record); --against surge refuses a Zhou run; `plot` draws figures/surge.png."""
  _run_dir(tmp_path / "s")
  _run_dir(tmp_path / "k", shift=0.2, sets=["scene.tank=[2.336, 0.38]", "scene.dp=0.0073",
                                            'scene.water=[{origin = [0.0, 0.0], '
                                            'size = [0.146, 0.292]}]'])
  assert cli.main(["metrics", str(tmp_path / "s"), str(tmp_path / "k")]) == 0
  out = capsys.readouterr().out.splitlines()
  assert out[0] == "| " + " | ".join(surge.TABLE_COLUMNS) + " |"
  assert len(out) == 2 + 3 + 3
  assert out[3] == ("| s: single-phase, a 0.05715 m, dp 0.0028575 (a/20) | martinmoyce-a2.25in "
                    "(57.1 mm) | 15 | 0.000 | -0.000 | -0.001 | 0.002 | 1.70 / 1.71 |")
  assert out[6].startswith("| k: single-phase, a 0.146 m, dp 0.0073 (a/20) | martinmoyce-a2.25in "
                           "(57.1 mm) | 15 | ")
  assert "| +0.199 |" in out[6]           # the 0.2 earlier front, to the 0.002 T sampling
  zhou = config.load_scene(os.path.join(ROOT, "configs", "zhou1999_single_phase.toml"))
  write_run_dir(tmp_path / "z", config.to_toml(zhou), [0.01], {"P": [0.0]}, {})
  assert cli.main(["metrics", str(tmp_path / "z"), "--against", "surge"]) == 2
  assert "0.500 times as high as wide" in capsys.readouterr().err
  runs = [(str(tmp_path / d), output.read_run(str(tmp_path / d))) for d in ("s", "k")]
  assert os.path.getsize(plots.surge(runs, str(tmp_path / "surge.png"))) > 0
  # profiles.png at the paper's instants by similarity: Zhou's 0.6 m as printed, this
  # column's 0.1143 m at 0.436 of them, those within its run
  assert plots.profile_times(0.6, 1.75) == pytest.approx(list(plots.PROFILE_TIMES))
  assert plots.profile_times(0.1143, 0.52) == pytest.approx(
      [0.3 * math.sqrt(0.1143 / 0.6) * k for k in (1, 2, 3)])


def test_the_shipped_column_collapses_as_koshizuka_and_oka_s():
  """configs/martin_moyce1952.toml at a/8 (the Zhou scenes' physics) to T 3.2: the front
  follows Koshizuka & Oka's record (at a/10-a/80 its RMSE of Z reads 0.16-0.39,
  docs/validation.md "Surge fronts"): within 0.3 in Z, the record lagging it by -0.1 to
  +0.3 in T, and its speed over the record's second half within 0.2 of theirs (measured
  0.144, -0.06, 1.34 against 1.17; with gravity at 4 m/s^2 the front reads 0.77, -0.89,
  0.71); the run stays healthy."""
  from sph2p_jax import api
  from sph2p_jax.measure import probes
  cfg = config.load_scene(SCENE, ["scene.dp=0.00714375", "time.t_end=0.175",
                                  "output.snapshots=false"])
  sc = api.build(cfg)
  a = surge.column(sc.spec)
  sol = api.simulate(sc, 0.175, probes=probes.from_config(sc.spec, sc.physics), every=0.002)
  assert int(sol.health.cause) == 0
  T = np.asarray(sol.times) * math.sqrt(2 * data.G / a)
  m = surge.front_metrics(T, np.asarray(sol.probes["front"]) / a,
                          *surge.reference("koshizukaoka"))
  assert m["points"] == 8 and m["lost_T"] is None
  assert m["rmse_Z"] < 0.3, m
  assert -0.1 < m["lag_T"] < 0.3, m
  assert abs(m["slope_run"] - m["slope_record"]) < 0.2, m
