"""metrics.py on synthetic series with known answers."""
import math
import os

import numpy as np
import pytest

from sph2p_jax.measure import metrics
from sph2p_jax.io import config, data

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _synthetic(t):
  """p*(t*): 0 until 2.5, a triangle peak 0.7 at 2.8, a plateau 0.5 until 5.5, a bump
  0.9 at 6.0, then 0.5 again."""
  p = np.zeros_like(t)
  rise = (t >= 2.5) & (t < 2.8)
  p[rise] = 0.7 * (t[rise] - 2.5) / 0.3
  fall = (t >= 2.8) & (t < 3.1)
  p[fall] = 0.7 - 0.2 * (t[fall] - 2.8) / 0.3
  p[(t >= 3.1)] = 0.5
  bump = np.abs(t - 6.0) < 0.2
  p[bump] = 0.5 + 0.4 * (1.0 - np.abs(t[bump] - 6.0) / 0.2)
  return p


def test_p_star_metrics_of_a_known_series():
  t = np.arange(0.0, 7.6, 0.001)
  p = _synthetic(t)
  ref_t = np.arange(2.0, 7.3, 0.01)
  m = metrics.p_star_metrics(t, p, ref_t, _synthetic(ref_t))
  assert m["impact_t_star"] == pytest.approx(2.5 + 0.1 / 0.7 * 0.3, abs=2e-3)
  assert m["first_peak_p_star"] == pytest.approx(0.7, abs=1e-3)
  assert m["first_peak_t_star"] == pytest.approx(2.8, abs=2e-3)
  assert m["plateau_p_star"] == pytest.approx(0.5, abs=1e-9)
  assert m["second_peak_p_star"] == pytest.approx(0.9, abs=1e-3)
  assert m["second_peak_t_star"] == pytest.approx(6.0, abs=2e-3)
  assert m["rmse_p_star_2.2_7"] == pytest.approx(0.0, abs=1e-3)
  # shifted by a constant 0.1 inside [2.2, 5.5]: the short-window RMSE is that constant
  m = metrics.p_star_metrics(t, p + 0.1, ref_t, _synthetic(ref_t))
  assert m["rmse_p_star_2.2_5.5"] == pytest.approx(0.1, abs=1e-6)
  assert m["rmse_p_star_2.2_7"] == pytest.approx(0.1, abs=1e-6)
  assert m["plateau_p_star"] == pytest.approx(0.6, abs=1e-9)


def test_rmse_of_a_late_run_counts_the_whole_delay():
  t = np.arange(0.0, 7.6, 0.001)
  ref_t = np.arange(2.0, 7.3, 0.01)
  late = metrics.p_star_metrics(t, _synthetic(t - 0.5), ref_t, _synthetic(ref_t))
  assert late["impact_t_star"] == pytest.approx(3.043, abs=2e-3)
  # over [2.5, 3.0] the late run reads 0 where the reference rises to 0.7 and more
  assert late["rmse_p_star_2.2_5.5"] > 0.15


def test_windows_the_run_does_not_cover_are_none():
  t = np.arange(0.0, 5.0, 0.001)
  ref_t = np.arange(2.0, 7.3, 0.01)
  m = metrics.p_star_metrics(t, _synthetic(t), ref_t, _synthetic(ref_t))
  assert m["plateau_p_star"] is None
  assert m["second_peak_p_star"] is None
  assert m["rmse_p_star_2.2_7"] is None and m["rmse_p_star_2.2_5.5"] is None
  flat = metrics.p_star_metrics(t, np.zeros_like(t), ref_t, _synthetic(ref_t))
  assert flat["impact_t_star"] is None and flat["first_peak_p_star"] is None


def test_pressure_metrics_in_si_match_the_nondimensional_ones():
  scale_t = math.sqrt(data.H_COLUMN / data.G)
  scale_p = data.RHO_WATER * data.G * data.H_COLUMN
  ref = data.load("buchner-P1")
  t = np.arange(0.0, 1.8, 0.005)
  p = np.interp(t, ref.t, ref.value)      # the experiment itself, sampled by a run
  m = metrics.pressure_metrics(t, p)
  assert m["rmse_p_star_2.2_7"] < 0.02
  assert m["rmse_buchner_P1_Pa"] == pytest.approx(m["rmse_p_star_2.2_7"] * scale_p, rel=1e-6)
  assert m["impact_t_star"] == pytest.approx(2.49, abs=0.03)
  assert m["plateau_p_star"] == pytest.approx(0.54, abs=0.02)
  assert m["second_peak_t_star"] == pytest.approx(5.83, abs=0.05)
  assert m["impact_time_s"] is not None and m["impact_time_s"] > m["impact_t_star"] * scale_t
  # a run stopped at t* 5 (1.24 s): no RMSE over [2.2, 7], in Pa as in p* (the Pa one was
  # scored over the part of the window the run had until 2026-12-25)
  cut = t < 5.0 * scale_t
  short = metrics.pressure_metrics(t[cut], p[cut])
  assert short["rmse_buchner_P1_Pa"] is None and short["rmse_p_star_2.2_7"] is None
  assert short["rmse_p_star_2.2_5.5"] is None and short["impact_t_star"] == m["impact_t_star"]


def test_p2_rmse_against_buchner_p2_and_the_probe_in_the_shipped_scenes():
  """The P2 metric: zero for Buchner's own series, 0.05 for it offset by p* 0.05; the
  shipped Zhou scenes carry a probe at P2 that zhou_p2_probe finds."""
  ref = data.load("buchner-P2")
  scale = data.RHO_WATER * data.G * data.H_COLUMN
  t = np.union1d(np.linspace(0.0, 1.8, 361), ref.t)      # the data's samples included
  p = np.interp(t, ref.t, ref.value, left=0.0, right=ref.value[-1])
  assert metrics.p2_metrics(t, p)["rmse_p_star_2.2_7"] == pytest.approx(0.0, abs=1e-6)
  assert metrics.p2_metrics(t, p + 0.05 * scale)["rmse_p_star_2.2_7"] == \
      pytest.approx(0.05, rel=1e-6)
  assert metrics.p2_metrics(t[t < 1.0], p[t < 1.0])["rmse_p_star_2.2_7"] is None
  for name in ("zhou1999_single_phase.toml", "zhou1999_two_phase.toml"):
    cfg = config.load_scene(os.path.join(ROOT, "configs", name))
    assert metrics.zhou_p2_probe(cfg) == "P2"


def test_rmse_against_the_simulated_reference():
  ref = data.load("trixi-H400-P160")
  assert metrics.reference_rmse(ref.t, ref.value, "trixi-H400-P160") == pytest.approx(0.0, abs=1e-9)
  shifted = ref.value + 0.1 * data.RHO_WATER * data.G * data.H_COLUMN
  assert metrics.reference_rmse(ref.t, shifted, "trixi-H400-P160") == pytest.approx(0.1, abs=1e-6)
  short = data.nondimensional_time(ref.t) < 6.0           # does not cover the window
  assert metrics.reference_rmse(ref.t[short], ref.value[short], "trixi-H400-P160") is None


@pytest.mark.parametrize("scene", ["zhou1999_single_phase.toml", "zhou1999_two_phase.toml"])
def test_the_shipped_scenes_probe_every_height_of_the_simulated_reference(scene):
  cfg = config.load_scene(os.path.join(ROOT, "configs", scene))
  assert metrics.zhou_reference_probes(cfg) == {
      "P": "trixi-H400-P160", "P006": "trixi-H400-P006", "P030": "trixi-H400-P030",
      "P060": "trixi-H400-P060"}
  # not the Zhou tank (its face probe, off the wall there, made a point)
  raw = config.read_scene(os.path.join(ROOT, "configs", scene), ["scene.tank=[3.5, 1.0]"])
  for p in raw["probes"]["pressure"]:
    p.pop("diameter", None)
  other = config.validate(raw)
  assert metrics.zhou_reference_probes(other) == {}
  assert metrics.zhou_face_probe(other) is None
  # the probe with a sensor face at P goes beside P, not in P's place
  assert metrics.zhou_gauges(cfg)[0] == "P"
  assert metrics.zhou_face_probe(cfg) == "P_D90"


def test_a_face_probe_at_p_is_reported_beside_the_point():
  t = np.linspace(0.0, 1.8, 721)
  scale = data.RHO_WATER * data.G * data.H_COLUMN
  p = _synthetic(data.nondimensional_time(t)) * scale
  out = metrics.zhou_metrics(t, {"P": p, "F": 0.5 * p}, "P", {}, face_probe="F")
  assert out["pressure_face"]["probe"] == "F"
  assert out["pressure_face"]["plateau_p_star"] == pytest.approx(
      0.5 * out["pressure"]["plateau_p_star"], rel=1e-6)
  assert "pressure_face" not in metrics.zhou_metrics(t, {"P": p}, "P", {})


def test_air_compression_reads_the_mach_number_and_density_change_of_the_air():
  from sph2p_jax.io.scene import physics_of
  from sph2p_jax.physics.state import AIR, BOUNDARY, FLUID, WATER
  cfg = config.load_scene(os.path.join(ROOT, "configs", "zhou1999_two_phase.toml"),
                          ["physics.c_air_ratio=4"])
  physics = physics_of(cfg)
  c_air, rho_air = float(physics.c0_air), float(physics.rho0_air)
  assert c_air == pytest.approx(4.0 * float(physics.c0_water), rel=1e-6)
  # air at 0.3 c_air and 5 % compressed; water and walls faster and denser, not counted
  snap = {"kind": np.array([FLUID, FLUID, FLUID, BOUNDARY]),
          "phase": np.array([AIR, AIR, WATER, WATER]),
          "velocity": np.array([[0.3 * c_air * 0.6, 0.3 * c_air * 0.8], [0.1, 0.0],
                                [50.0, 0.0], [90.0, 0.0]]),
          "density": np.array([rho_air, 1.05 * rho_air, 1100.0, 2000.0])}
  got = metrics.air_compression(snap, physics)
  assert got["mach"] == pytest.approx(0.3, rel=1e-5)
  assert got["density_change"] == pytest.approx(0.05, rel=1e-4)
  water_only = dict(snap, phase=np.array([WATER] * 4))
  assert metrics.air_compression(water_only, physics) == {"mach": None, "density_change": None}


def test_highest_water_is_the_top_water_particle_not_air_nor_wall():
  from sph2p_jax.physics.state import AIR, BOUNDARY, FLUID, WATER
  snap = {"kind": np.array([FLUID, FLUID, FLUID, BOUNDARY]),
          "phase": np.array([WATER, WATER, AIR, WATER]),
          "position": np.array([[0.1, 0.3], [2.0, 0.87], [1.0, 0.95], [0.0, 1.01]])}
  assert metrics.highest_water(snap) == pytest.approx(0.87)
  assert metrics.highest_water(dict(snap, phase=np.array([AIR] * 4))) is None


def test_into_walls_measures_how_far_fluid_has_gone_past_the_tank_faces():
  """A 1 m x 0.5 m tank at dp 0.1: a lattice at rest (half a spacing inside) reads (0, 0);
  particles moved past the right wall by 0.07 m and into the lid by 0.03 m read the
  deepest, 0.07 m, and one past dp / 2; without a lid the top does not count; wall
  particles never count, nor an empty snapshot."""
  from sph2p_jax.physics.state import BOUNDARY
  xs, ys = np.meshgrid(np.arange(10) * 0.1 + 0.05, np.arange(5) * 0.1 + 0.05)
  pos = np.stack([xs.ravel(), ys.ravel()], 1)
  kind = np.zeros(len(pos), np.int8)
  walls = np.array([[-0.05, 0.2], [1.05, 0.2], [0.5, 0.55], [0.5, -0.35]])
  snap = {"position": np.concatenate([pos, walls]), "kind": np.concatenate(
      [kind, np.full(4, BOUNDARY, np.int8)]), "phase": np.zeros(len(pos) + 4, np.int8)}
  assert metrics.into_walls(snap, [1.0, 0.5], 0.1) == (0.0, 0)
  moved = dict(snap, position=snap["position"].copy())
  moved["position"][9] = [1.07, 0.05]        # past the right wall, beyond dp / 2
  moved["position"][45] = [0.55, 0.53]      # into the lid, short of dp / 2
  depth, past = metrics.into_walls(moved, [1.0, 0.5], 0.1)
  assert depth == pytest.approx(0.07) and past == 1
  assert metrics.into_walls(moved, [1.0, 0.5], 0.1, lid=False)[0] == pytest.approx(0.07)
  moved["position"][9] = [0.95, 0.05]
  assert metrics.into_walls(moved, [1.0, 0.5], 0.1)[0] == pytest.approx(0.03)
  assert metrics.into_walls(moved, [1.0, 0.5], 0.1, lid=False) == (0.0, 0)
  empty = {"position": walls, "kind": np.full(4, BOUNDARY, np.int8), "phase": np.zeros(4)}
  assert metrics.into_walls(empty, [1.0, 0.5], 0.1) == (None, None)


def test_binned_averages_uneven_points_per_bin():
  """metrics.binned: the mean t and value of each non-empty bin, in order: a cluster of
  points weighs as one bin (a digitised reference's dense stretch)."""
  t = np.array([0.001, 0.002, 0.003, 0.004, 0.015, 0.031])
  v = np.array([1.0, 3.0, 1.0, 3.0, 5.0, 7.0])
  bt, bv = metrics.binned(t, v, 0.01)
  np.testing.assert_allclose(bt, [0.0025, 0.015, 0.031])
  np.testing.assert_allclose(bv, [2.0, 5.0, 7.0])


def test_a_level_gauge_by_window_and_the_instant_it_rises():
  """level_window_rmse reads a gauge against Zhou's by window of t* (a window from the
  release counts from probes.csv's first row); first_above and zhou_metrics' instant the
  thrown-back wave lifts each gauge over H / 3."""
  ref = data.load("zhou-H1")
  # as probes.csv (one interval in) and at the gauge's own instants, so that the series
  # reads the experiment exactly where it is compared
  t = np.unique(np.r_[np.arange(0.005, 1.755, 0.005), ref.t[(ref.t > 0.005) & (ref.t < 1.75)]])
  exact = np.interp(t, ref.t, ref.value)
  s1 = 1.0 / math.sqrt(data.G / data.H_COLUMN)       # t* 1 in s
  level = np.where(t < 4.0 * s1, exact + 0.02, exact)  # 2 cm high before t* 4
  before, after, whole = metrics.level_window_rmse(t, level, "zhou-H1", [0.0, 3.9, 7.0])
  assert before == pytest.approx(0.02, abs=1e-9) and after == pytest.approx(0.0, abs=1e-9)
  n_before = np.sum(data.nondimensional_time(ref.t) <= 3.9)
  assert whole == pytest.approx(0.02 * math.sqrt(n_before / np.sum(
      data.nondimensional_time(ref.t) <= 7.0)), rel=0.05)
  # a run that ends at t* 6 covers no window past it
  short = t < 6.0 * s1
  assert metrics.level_window_rmse(t[short], exact[short], "zhou-H1", [0.0, 7.0]) == [None, None]
  assert metrics.first_above([0.0, 1.0, 2.0, 3.0], [0.0, 0.1, 0.3, 0.5], 0.2) == 2.0
  assert metrics.first_above([0.0, 1.0], [0.0, 0.1], 0.2) is None
  # the experiment's own instants (its digitised samples): H1 at 1.357 s, S1 at 1.618 s
  m = metrics.zhou_metrics(t, {"H1": exact}, None, {"H1": "zhou-H1"})
  assert metrics.level_rise_experiment("zhou-H1") == pytest.approx(1.357, abs=1e-3)
  assert metrics.level_rise_experiment("zhou-H2") == pytest.approx(1.618, abs=1e-3)
  assert m["level_rise_H1_s"] == pytest.approx(1.357, abs=0.005)
  dry = metrics.zhou_metrics(t, {"S1": np.zeros_like(t)}, None, {"S1": "zhou-H2"})
  assert dry["level_rise_S1_s"] is None
  # the level RMSE over t = 0 to 1.75 s (LEVEL_WINDOW_S): 2 cm high before t* 4 gives
  # the RMSE of those samples among the window's; a run stopped at 1.0 s, before the
  # thrown-back wave, gets none (it would otherwise be scored over its own 1.0 s)
  inside = (ref.t >= 0.0) & (ref.t <= 1.75)
  high = inside & (data.nondimensional_time(ref.t) < 4.0)
  m = metrics.zhou_metrics(t, {"H1": level}, None, {"H1": "zhou-H1"})
  assert m["rmse_level_H1_m"] == pytest.approx(0.02 * math.sqrt(high.sum() / inside.sum()),
                                               rel=1e-6)
  early = t <= 1.0
  m = metrics.zhou_metrics(t[early], {"H1": level[early]}, None, {"H1": "zhou-H1"})
  assert m["rmse_level_H1_m"] is None
  assert metrics.level_rmse(t[early], exact[early] + 0.02, "zhou-H1") is None
  assert metrics.level_rmse(t, exact + 0.02, "zhou-H1") == pytest.approx(0.02, rel=1e-6)


def test_bore_meets_mass_and_momentum_across_its_front():
  """metrics.bore: the depth and speed of a piston's bore (shallow-water theory) satisfy
  h1 (W - U) = d W and U = (h1 - d) sqrt(g (h1 + d) / (2 h1 d)); weak bores tend to the
  linear long wave (h1 - d = U d / sqrt(g d), W = sqrt(g d))."""
  h1, W = metrics.bore(0.3, 0.3)
  assert h1 == pytest.approx(0.35461, abs=1e-5) and W == pytest.approx(1.9482, abs=1e-4)
  for U, d in ((0.3, 0.3), (0.6, 0.3), (0.4, 0.16), (3.0, 0.1)):
    h1, W = metrics.bore(U, d)
    assert h1 * (W - U) == pytest.approx(d * W, rel=1e-9)
    assert (h1 - d) * math.sqrt(9.81 * (h1 + d) / (2 * h1 * d)) == pytest.approx(U, rel=1e-9)
  h1, W = metrics.bore(1e-4, 0.3)
  c = math.sqrt(9.81 * 0.3)
  assert (h1 - 0.3) == pytest.approx(1e-4 * 0.3 / c, rel=1e-3) and W == pytest.approx(c, rel=1e-3)
  with pytest.raises(ValueError, match="a bore needs"):
    metrics.bore(0.0, 0.3)


def test_piston_waves_meet_the_dispersion_relation_and_biesel_s_limits():
  """metrics.piston_waves: omega^2 = g k tanh(kd); H / S = 2 (cosh 2kd - 1) / (sinh 2kd
  + 2kd), which tends to kd in shallow water (the paddle's stroke spread over the water
  column a long wave moves) and to 2 in deep water; the group velocity from c to c / 2."""
  w = metrics.piston_waves(0.08, 1.2, 0.3)          # configs/piston_waves.toml
  assert w["kd"] == pytest.approx(1.0647, abs=1e-4) and w["L"] == pytest.approx(1.7704, abs=1e-4)
  assert w["H_over_S"] == pytest.approx(1.0405, abs=1e-4) and w["H"] == pytest.approx(0.08324, abs=1e-5)
  for T, d in ((1.2, 0.3), (0.5, 1.0), (10.0, 0.1)):
    w = metrics.piston_waves(0.1, T, d)
    omega = 2 * math.pi / T
    assert 9.81 * w["k"] * math.tanh(w["kd"]) == pytest.approx(omega ** 2, rel=1e-9)
    assert w["c"] * T == pytest.approx(w["L"], rel=1e-12)
    assert w["c"] / 2 < w["cg"] < w["c"]
  shallow, deep = metrics.piston_waves(0.1, 60.0, 0.1), metrics.piston_waves(0.1, 0.3, 5.0)
  assert shallow["H_over_S"] == pytest.approx(shallow["kd"], rel=1e-3)
  assert deep["H_over_S"] == pytest.approx(2.0, rel=1e-6) and deep["H"] == pytest.approx(0.2)
  with pytest.raises(ValueError, match="piston waves need"):
    metrics.piston_waves(0.1, 0.0, 0.3)


def test_wave_height_fits_the_first_two_harmonics_over_whole_periods():
  """metrics.wave_height on a synthetic series: a mean, a first harmonic of height 0.08 m
  at any phase and a second of 0.01 m come back to round-off, over the whole periods of
  the window only (a transient before it does not count); a window shorter than a
  period or off the series is refused."""
  t = np.arange(0.0, 10.0, 0.01)
  omega = 2 * math.pi / 1.2
  eta = 0.3 + 0.04 * np.cos(omega * t + 0.7) + 0.005 * np.sin(2 * omega * t + 0.2)
  eta = np.where(t < 2.0, 0.3, eta)                   # at rest before the waves arrive
  h = metrics.wave_height(t, eta, 1.2, (2.0, 9.9))
  assert h["periods"] == 6
  assert h["H1"] == pytest.approx(0.08, abs=1e-12) and h["H2"] == pytest.approx(0.01, abs=1e-12)
  assert h["mean"] == pytest.approx(0.3, abs=1e-12)
  assert 0.08 < h["crest_trough"] < 0.09               # crests sharpened by the second
  assert metrics.wave_height(t, eta, 1.2, (0.0, 9.9))["H1"] < 0.075   # the rest counted
  for window in ((2.0, 3.0), (9.0, 11.0)):
    with pytest.raises(ValueError, match="holds no whole period"):
      metrics.wave_height(t, eta, 1.2, window)


def test_a_pockets_size_prints_small_3d_volumes_with_their_digits():
  """The table's entrapped-air and enclosed-void cells: m^2 in 2-D, m^3 in 3-D (the
  header says both); four decimals would print a 3-D pocket under 5e-5 m^3 as 0."""
  assert metrics._area(0.113) == "0.1130" and metrics._area(1.024e-3) == "0.0010"
  assert metrics._area(2.5e-5) == "2.500e-05" and metrics._area(0.0) == "0.0000"
  assert "max entrapped air [m^2; m^3 in 3-D] (t)" in metrics.TABLE_COLUMNS
