"""Probes on analytic states: hydrostatic pressure, flat water levels, the water front."""
from __future__ import annotations

import dataclasses
import os

import jax
import numpy as np
import pytest

from sph2p_jax.physics import eos
from sph2p_jax.measure import probes
from sph2p_jax.io import config
from sph2p_jax.physics.params import make_physics
from sph2p_jax.physics.state import AIR, BOUNDARY, FLUID, WATER, make_state

DP = 0.02
W, H, TOP = 0.6, 0.4, 0.6     # water block [0, W] x [0, H]; air (two-phase) up to TOP
G, RHO_W, RHO_A = 9.81, 1000.0, 1.29
H_FACTOR = 1.5
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _lattice(x0, x1, y0, y1, dp=DP):
  xs = np.arange(x0 + dp / 2, x1 - 1e-9, dp)
  ys = np.arange(y0 + dp / 2, y1 - 1e-9, dp)
  X, Y = np.meshgrid(xs, ys, indexing="ij")
  return np.stack([X.ravel(), Y.ravel()], axis=-1)


def _hydrostatic(two_phase: bool, p_background: float = 0.0, extra=(), air_top=TOP):
  """Water at rest up to H (and air above up to ``air_top``) with densities in hydrostatic
  balance.

  extra: additional water particles (positions) with rest density, e.g. spray.
  """
  phys = make_physics(dim=2, dp=DP, gravity=[0.0, -G], water_depth=H, two_phase=two_phase,
                      h_factor=H_FACTOR, p_background=p_background, wall_model="mirror",
                      visc_alpha=0.1, viscosity_form="all_pairs")
  B = float(phys.B)
  water = _lattice(0.0, W, 0.0, H)
  p_top = RHO_A * G * (air_top - H) if two_phase else 0.0
  p_w = RHO_W * G * (H - water[:, 1]) + p_top
  pos = [water]
  dens = [np.asarray(eos.density_from_pressure(p_w + p_background, RHO_W, B, 7.0,
                                               p_background))]
  phase = [np.full(len(water), WATER)]
  mass = [np.full(len(water), RHO_W * DP**2)]
  if two_phase:
    air = _lattice(0.0, W, H, air_top)
    p_a = RHO_A * G * (air_top - air[:, 1])
    pos.append(air)
    dens.append(np.asarray(eos.density_from_pressure(p_a + p_background, RHO_A, B, 1.4,
                                                     p_background)))
    phase.append(np.full(len(air), AIR))
    mass.append(np.full(len(air), RHO_A * DP**2))
  if len(extra):
    extra = np.asarray(extra, float).reshape(-1, 2)
    pos.append(extra)
    dens.append(np.full(len(extra), RHO_W))
    phase.append(np.full(len(extra), WATER))
    mass.append(np.full(len(extra), RHO_W * DP**2))
  pos = np.concatenate(pos)
  state = make_state(pos, np.zeros_like(pos), np.concatenate(dens), np.concatenate(mass),
                     np.concatenate(phase), np.full(len(pos), FLUID))
  return state, phys


@pytest.fixture(scope="module")
def single():
  return _hydrostatic(False)


@pytest.fixture(scope="module")
def two():
  return _hydrostatic(True)


# --------------------------------------------------------------------------- pressure

@pytest.mark.parametrize("y", [0.1, 0.25])
def test_hydrostatic_pressure_single_phase(single, y):
  state, phys = single
  p = float(probes.pressure_probe([0.3, y], phys)(state))
  assert p == pytest.approx(RHO_W * G * (H - y), rel=0.01)


def test_pressure_probe_reports_gauge_pressure_over_background():
  state, phys = _hydrostatic(False, p_background=1.0e5)
  y = 0.15
  p = float(probes.pressure_probe([0.3, y], phys)(state))
  assert p == pytest.approx(RHO_W * G * (H - y), rel=0.01)
  absolute = float(probes.interpolated_pressure(state, np.array([0.3, y], np.float32), phys))
  assert absolute == pytest.approx(1.0e5 + RHO_W * G * (H - y), rel=1e-3)


def test_hydrostatic_pressure_two_phase_gauge_against_ambient_air(two):
  state, phys = two
  y = 0.2
  amb = probes.ambient_point([W, TOP], phys)
  np.testing.assert_allclose(amb, [W / 2, TOP - 2 * phys.h])
  p_abs = RHO_W * G * (H - y) + RHO_A * G * (TOP - H)
  p_amb = RHO_A * G * (TOP - amb[1])
  gauge = float(probes.pressure_probe([0.3, y], phys, amb)(state))
  assert gauge == pytest.approx(p_abs - p_amb, rel=0.01)
  # without an ambient point the probe subtracts only p_background (0 here)
  absolute = float(probes.pressure_probe([0.3, y], phys)(state))
  assert absolute == pytest.approx(p_abs, rel=0.01)


def test_wall_offset_point_moves_wall_points_inward_by_h():
  tank = [3.22, 1.0]
  h = H_FACTOR * 0.03
  np.testing.assert_allclose(probes.wall_offset_point([3.22, 0.16], tank, h), [3.22 - h, 0.16])
  np.testing.assert_allclose(probes.wall_offset_point([0.0, 0.5], tank, h), [h, 0.5])
  np.testing.assert_allclose(probes.wall_offset_point([1.0, 0.0], tank, h), [1.0, h])
  np.testing.assert_allclose(probes.wall_offset_point([1.0, 1.0], tank, h), [1.0, 1.0 - h])
  np.testing.assert_allclose(probes.wall_offset_point([0.0, 0.0], tank, h), [h, h])
  np.testing.assert_allclose(probes.wall_offset_point([1.5, 0.3], tank, h), [1.5, 0.3])
  point = [3.22, 0.16]
  probes.wall_offset_point(point, tank, h)
  assert point == [3.22, 0.16]           # the input is not modified


def test_from_config_builds_the_scene_probes():
  cfg = config.load_scene(os.path.join(ROOT, "configs", "zhou1999_two_phase.toml"))
  phys = make_physics(dim=2, dp=0.03, gravity=[0.0, -G], water_depth=0.6, two_phase=True,
                      h_factor=1.5, wall_model="mirror")
  fns = probes.from_config(cfg, phys)
  assert list(fns) == ["P", "P_D90", "P2", "P006", "P030", "P060", "H1", "S1", "runup", "front"]
  assert all(callable(f) for f in fns.values())


@pytest.mark.parametrize("diameter, spacing", [(0.09, 0.005), (0.09, 0.03), (0.02, 0.05)])
def test_a_2d_sensor_face_weighs_each_strip_by_the_disk_area_in_it(diameter, spacing):
  pts, w = probes.sensor_face([3.22, 0.16], 0, diameter, spacing)
  r = diameter / 2
  assert w.sum() == pytest.approx(1.0, abs=1e-12) and (w > 0).all()
  np.testing.assert_allclose(pts[:, 0], 3.22)                    # on the wall
  assert len(pts) == max(2, int(np.ceil(diameter / spacing)))
  assert np.diff(pts[:, 1]).max() <= spacing + 1e-12
  assert pts[:, 1].min() > 0.16 - r and pts[:, 1].max() < 0.16 + r
  s = (pts[:, 1] - 0.16) / r
  assert np.sum(w * s) == pytest.approx(0.0, abs=1e-12)          # linear: the centre's value
  if len(pts) >= 18:
    # the mean of s^2 over a disk seen edge-on is 1/4 (its value at the strips' middles,
    # within the midpoint rule's error)
    assert np.sum(w * s * s) == pytest.approx(0.25, rel=0.01)
  # each strip's weight is the disk's area in it: the middle strips weigh the most
  assert w[len(w) // 2] == w.max()


def test_a_3d_sensor_face_is_the_disk_on_the_wall():
  pts, w = probes.sensor_face([0.5, 0.3, 0.2], 0, 0.1, 0.005)
  assert w.sum() == pytest.approx(1.0, abs=1e-12)
  np.testing.assert_allclose(pts[:, 0], 0.5)
  u, v = (pts[:, 1] - 0.3) / 0.05, (pts[:, 2] - 0.2) / 0.05
  assert np.sum(w * u) == pytest.approx(0.0, abs=1e-12)
  assert np.sum(w * v) == pytest.approx(0.0, abs=1e-12)
  assert np.sum(w * (u * u + v * v)) == pytest.approx(0.5, rel=0.02)   # over a disk, r^2 / 2
  assert (u * u + v * v).max() < (1 + 0.1 * np.sqrt(2)) ** 2           # cells touching the disk


def test_a_face_probe_reads_the_mean_of_its_points(single):
  """Over still water the pressure is linear in height: the face reads its centre's
  hydrostatic pressure; and it is the weighted mean of point probes at its points."""
  state, phys = single
  face = probes.sensor_face([0.3, 0.2], 0, 0.09, DP / 2)
  p = float(jax.jit(probes.pressure_probe([0.3, 0.2], phys, face=face))(state))
  assert p == pytest.approx(RHO_W * G * (H - 0.2), rel=0.01)
  each = jax.jit(jax.vmap(lambda q: probes.pressure_probe(q, phys)(state)))(face[0])
  assert p == pytest.approx(float(np.sum(face[1] * np.asarray(each))), rel=1e-5)
  # a face reaching past the surface reads more than its centre: the water below the
  # centre weighs more than the dry part above takes away (beyond 2 h of the water
  # it reads 0 gauge pressure, not the tension a line continued upwards would)
  top = probes.sensor_face([0.3, H - 0.01], 0, 0.2, DP / 2)
  p_top = float(jax.jit(probes.pressure_probe([0.3, H - 0.01], phys, face=top))(state))
  p_mid = float(probes.pressure_probe([0.3, H - 0.01], phys)(state))
  assert 0 < p_mid and p_top > 1.5 * p_mid


def test_from_config_puts_a_sensor_face_on_the_built_wall():
  """A face probe at P on the Zhou tank (dp 0.03: the impact wall built at 3.21 m) reads
  its points on the built wall: the same as pressure_probe over sensor_face there."""
  cfg = config.load_scene(os.path.join(ROOT, "configs", "zhou1999_single_phase.toml"),
                          ["scene.dp=0.03"])
  cfg["probes"]["pressure"] = [dict(cfg["probes"]["pressure"][0], name="F90", diameter=0.09)]
  cfg = config.validate(cfg)
  phys = make_physics(dim=2, dp=0.03, gravity=[0.0, -G], water_depth=0.6, two_phase=False,
                      h_factor=1.5)
  fn = probes.from_config(cfg, phys)["F90"]
  xs = np.arange(0.015, 3.21, 0.03)
  ys = np.arange(0.015, 0.6, 0.03)
  X, Y = np.meshgrid(xs, ys, indexing="ij")
  pos = np.stack([X.ravel(), Y.ravel()], -1)
  rho = np.asarray(eos.density_from_pressure(RHO_W * G * (0.6 - pos[:, 1]), RHO_W,
                                             float(phys.B), 7.0, 0.0))
  state = make_state(pos, np.zeros_like(pos), rho, np.full(len(pos), RHO_W * 0.03**2),
                     np.full(len(pos), WATER), np.full(len(pos), FLUID))
  face = probes.sensor_face([3.21, 0.16], 0, 0.09, 0.015)
  expect = float(probes.pressure_probe([3.21, 0.16], phys, face=face)(state))
  assert float(fn(state)) == pytest.approx(expect, rel=1e-6)
  assert float(fn(state)) == pytest.approx(RHO_W * G * (0.6 - 0.16), rel=0.03)


# --------------------------------------------------------------------------- level

def test_level_single_phase_flat_surface(single):
  state, phys = single
  level = float(probes.level_probe(0.3, TOP, DP, phys)(state))
  assert abs(level - H) <= DP / 2


def test_level_two_phase_flat_surface(two):
  state, phys = two
  level = float(probes.level_probe(0.3, TOP, DP, phys)(state))
  assert abs(level - H) <= DP / 2


@pytest.mark.parametrize("two_phase", [False, True])
def test_level_is_the_wetted_length_not_the_top_of_a_jet_above(two_phase):
  """A slab of water 3 dp thick hanging above the column (a jet crossing the gauge) adds
  its thickness to the level, not the air gap under it."""
  slab = _lattice(0.2, 0.4, TOP - 4 * DP, TOP - DP)
  state, phys = _hydrostatic(two_phase, extra=slab)
  if two_phase:   # the slab replaces the air it overlaps
    x = np.asarray(state.position)
    keep = ~((np.asarray(state.phase) == AIR)
             & np.any(np.all(np.isclose(x[:, None, :], slab[None]), -1), axis=1))
    state = jax.tree.map(lambda a: a[keep] if np.ndim(a) else a, state)
  level = float(probes.level_probe(0.3, TOP, DP, phys)(state))
  assert abs(level - (H + 3 * DP)) <= DP


def test_level_counts_a_jet_in_empty_space_by_its_thickness():
  """Above an air that fills the tank only to scene.air_top there is empty space: a
  slab 3 dp thick there wets the gauge by its thickness, as single-phase (normalised
  by the fluid alone, each of its particles would wet its whole kernel support: 3 dp
  + 2 x 2h), and the air below still reads dry."""
  slab = _lattice(0.2, 0.4, TOP - 4 * DP, TOP - DP)
  state, phys = _hydrostatic(True, extra=slab, air_top=H + 4 * DP)
  level = float(probes.level_probe(0.3, TOP, DP, phys)(state))
  assert abs(level - (H + 3 * DP)) <= DP
  assert abs(float(probes.level_probe(W - 0.05, TOP, DP, phys)(state)) - H) <= DP / 2


def test_wetted_length_interpolates_each_crossing_and_counts_the_rest():
  """Samples at step / 2, 3 step / 2, ...; phi linear between them."""
  wl = lambda phi, step=0.1: float(probes.wetted_length(np.asarray(phi, float), step))
  assert wl([1.0, 1.0, 1.0, 1.0]) == pytest.approx(0.4)        # the count times step
  assert wl([1.0, 0.8, 0.6, 0.4, 0.2]) == pytest.approx(0.30)  # the crossing at 0.30
  assert wl([0.0, 0.0, 0.9, 0.9, 0.0]) == pytest.approx(0.35 + 0.04 / 0.9 - (0.15 + 0.05 / 0.9))
  assert wl([0.2, 0.6, 0.2], 1.0) == pytest.approx(0.5)         # a wet band 0.5 thick
  assert wl([0.0, 0.0, 0.0]) == 0.0


@pytest.mark.parametrize("two_phase", [False, True])
def test_a_level_follows_the_water_with_a_gradient(two_phase):
  """Stretching the water column upwards by a factor 1 + e (its floor stays; the air
  above lifted with its surface) raises its surface by H e: d level / d e = H (within
  8 %: the stretched water is sparser, its kernel filling lower), where a count of wet samples had a
  gradient of 0 (a level could not be a gradient target of calibrate); and the level
  moves continuously: a stretch that lifts the surface by dp / 8, half a sample, reads
  about dp / 8 higher (the count read the same or a whole sample more)."""
  state, phys = _hydrostatic(two_phase)
  water = np.asarray(state.phase) == WATER
  gauge = probes.level_probe(0.3, TOP, DP, phys)

  def stretched(e):
    y = state.position[:, 1]
    up = jax.numpy.where(water, y * e, H * e)
    return gauge(dataclasses.replace(state, position=state.position.at[:, 1].add(up)))

  base = float(stretched(0.0))
  assert float(jax.grad(stretched)(0.0)) == pytest.approx(H, rel=0.08)
  assert float(stretched(DP / 8 / H)) - base == pytest.approx(DP / 8, rel=0.15)


def test_level_is_zero_where_there_is_no_water(single):
  state, phys = single
  assert float(probes.level_probe(W + 0.2, TOP, DP, phys)(state)) == 0.0


# --------------------------------------------------------------------------- front

def test_front_of_a_block(single):
  state, _ = single
  front = float(probes.front_probe(W + 0.6, DP)(state))
  assert abs(front - W) <= DP


def test_front_ignores_an_isolated_spray_particle():
  state, _ = _hydrostatic(False, extra=[[W + 0.3, 0.05]])
  front = float(probes.front_probe(W + 0.6, DP)(state))
  assert abs(front - W) <= DP


def test_front_ignores_a_detached_clump_beyond_a_gap():
  clump = _lattice(W + 0.2, W + 0.26, 0.0, 0.06)      # 3 x 3 particles, 0.2 m ahead
  state, _ = _hydrostatic(False, extra=clump)
  front = float(probes.front_probe(W + 0.6, DP)(state))
  assert abs(front - W) <= DP
  # a contiguous tongue of water along the floor does move it
  tongue = _lattice(W, W + 0.2, 0.0, 0.04)             # 2 rows: 4 particles per column
  state, _ = _hydrostatic(False, extra=tongue)
  front = float(probes.front_probe(W + 0.6, DP)(state))
  assert abs(front - (W + 0.2)) <= DP


def test_front_is_zero_without_enough_water_in_any_column(single):
  state, _ = single
  # each 2 dp column holds 2 x 20 = 40 water particles
  assert float(probes.front_probe(W + 0.6, DP, min_particles=41)(state)) == 0.0
  assert abs(float(probes.front_probe(W + 0.6, DP, min_particles=40)(state)) - W) <= DP


def test_front_ignores_air(two):
  state, _ = two
  front = float(probes.front_probe(W + 0.6, DP)(state))
  assert abs(front - W) <= DP


def test_a_velocity_gauge_reads_the_fluid_velocity_at_its_point(single, two):
  """probes.velocity_probe: a uniform flow read exactly, a shear flow at its point's value
  (Shepard interpolation is exact for a linear field inside a lattice), 0 where no fluid
  is within 2 h; two-phase the phase that wets the point."""
  state, phys = single
  pos = np.asarray(state.position)
  shear = np.stack([1.5 + 2.0 * pos[:, 1], -0.5 * np.ones(len(pos))], -1)
  st = state.replace(velocity=jax.numpy.asarray(shear, state.velocity.dtype))
  u = [float(jax.jit(probes.velocity_probe([0.3, 0.2], a, phys))(st)) for a in (0, 1)]
  assert u == pytest.approx([1.5 + 2.0 * 0.2, -0.5], rel=1e-5)
  assert float(probes.velocity_probe([0.3, H + 0.2], 0, phys)(st)) == 0.0   # dry
  state, phys = two
  air = np.asarray(state.phase) == AIR
  v = np.where(air[:, None], [-3.0, 0.25], [1.0, 0.0])
  st = state.replace(velocity=jax.numpy.asarray(v, state.velocity.dtype))
  read = lambda pt, a: float(jax.jit(probes.velocity_probe(pt, a, phys))(st))
  assert read([0.3, H - 2 * DP], 0) == pytest.approx(1.0, rel=1e-5)     # wet: the water
  assert read([0.3, H + 2 * DP], 0) == pytest.approx(-3.0, rel=1e-5)    # the air
  assert read([0.3, H + 2 * DP], 1) == pytest.approx(0.25, rel=1e-5)


def test_from_config_names_a_velocity_gauge_by_its_components():
  cfg = config.load_scene(os.path.join(ROOT, "configs", "zhou1999_single_phase.toml"),
                          ["scene.dp=0.05", "probes.velocity=[{name=\"U\", point=[2.0, 0.05]}]"])
  phys = make_physics(dim=2, dp=0.05, gravity=[0.0, -G], water_depth=0.6, two_phase=False,
                      h_factor=1.5)
  fns = probes.from_config(cfg, phys)
  assert list(fns)[-2:] == ["U_velx", "U_vely"] and "U" not in fns


def test_maxz_reads_the_highest_water_near_its_line(single, two):
  """probes.maxz_probe (DualSPHysics' GaugeMaxZ): the top water particle within distlimit
  of the vertical line, not the air above it nor a wall particle, nor water beyond the
  line's height or farther than distlimit; the foot's height where none is there; a
  gradient of 1 to that particle's height."""
  top = H - DP / 2                                   # the lattice's top row
  for state, phys in (single, two):
    assert float(jax.jit(probes.maxz_probe([0.3, 0.0], 1.0, DP))(state)) == pytest.approx(top)
  state, phys = single
  pos = np.asarray(state.position)
  # a water drop 0.1 m over the line, another 0.05 m beside it, a wall particle higher
  extra = np.array([[0.31, H + 0.1], [0.36, H + 0.2], [0.30, H + 0.3]])
  st = make_state(np.concatenate([pos, extra]), np.zeros((len(pos) + 3, 2)),
                  np.full(len(pos) + 3, RHO_W), np.full(len(pos) + 3, RHO_W * DP**2),
                  np.full(len(pos) + 3, WATER),
                  np.r_[np.full(len(pos) + 2, FLUID), BOUNDARY])
  read = lambda foot, height, dist: float(probes.maxz_probe(foot, height, dist)(st))
  assert read([0.3, 0.0], 1.0, DP) == pytest.approx(H + 0.1)
  assert read([0.3, 0.0], 1.0, 0.07) == pytest.approx(H + 0.2)      # the second in reach
  assert read([0.3, 0.0], H + 0.05, DP) == pytest.approx(top)       # the drop above the line
  assert read([0.3, H + 0.15], 0.5, DP) == pytest.approx(H + 0.15)  # none: the foot
  assert read([W + 0.2, 0.0], 1.0, DP) == pytest.approx(0.0)        # dry: the foot
  grad = jax.grad(lambda p: probes.maxz_probe([0.3, 0.0], 1.0, DP)(st.replace(position=p)))(
      st.position)
  assert float(grad[len(pos), 1]) == 1.0 and float(np.abs(np.asarray(grad)).sum()) == 1.0


def test_from_config_builds_a_maxz_gauge_on_the_tank_as_built():
  """The foot on the impact wall moves onto the wall as built; height defaults to the
  tank's top, distlimit to 2 dp; config refuses a foot outside the tank and a name
  taken."""
  maxz = "probes.maxz=[{name=\"R\", point=[3.22, 0.0]}]"
  cfg = config.load_scene(os.path.join(ROOT, "configs", "zhou1999_single_phase.toml"),
                          ["scene.dp=0.05", maxz])
  phys = make_physics(dim=2, dp=0.05, gravity=[0.0, -G], water_depth=0.6, two_phase=False,
                      h_factor=1.5)
  fns = probes.from_config(cfg, phys)
  assert "R" in fns
  built = 3.2                                        # the lattice's 64 columns of 0.05 m
  pos = np.array([[built - 0.09, 0.9], [built - 0.11, 0.95], [built - 0.01, 1.2]])
  st = make_state(pos, np.zeros_like(pos), np.full(3, RHO_W), np.full(3, RHO_W * 0.05**2),
                  np.full(3, WATER), np.full(3, FLUID))
  assert float(fns["R"](st)) == pytest.approx(0.9)   # within 2 dp; the last above the lid
  for bad, msg in (("probes.maxz=[{name=\"R\", point=[3.5, 0.0]}]",
                    "probes.maxz[R].point: component 0 = 3.5 m is outside the tank"),
                   ("probes.maxz=[{name=\"H1\", point=[2.0, 0.0]}]",
                    "probes: probe name 'H1' is used twice")):
    with pytest.raises(config.ConfigError) as err:
      config.load_scene(os.path.join(ROOT, "configs", "zhou1999_single_phase.toml"), [bad])
    assert str(err.value).startswith(msg), str(err.value)


def test_clip_negative_reads_tension_as_zero(single):
  """Water in tension (density 1 % below rho0) reads about -B (1 - 0.99^7) without the
  clip and 0 with it; the clip leaves a compressed reading alone."""
  state, phys = single
  stretched = state.replace(density=state.density * 0.0 + 0.99 * RHO_W)
  raw = float(probes.pressure_probe([0.3, 0.1], phys, method="interpolated")(stretched))
  clipped = float(probes.pressure_probe([0.3, 0.1], phys, method="interpolated",
                                        clip_negative=True)(stretched))
  assert raw == pytest.approx(float(phys.B) * (0.99**7 - 1.0), rel=1e-3)
  assert clipped == 0.0
  at_rest = float(probes.pressure_probe([0.3, 0.1], phys, clip_negative=True)(state))
  assert at_rest == pytest.approx(float(probes.pressure_probe([0.3, 0.1], phys)(state)))


def test_patch_points_are_the_midpoints_of_cells_no_larger_than_the_spacing():
  pts, dA, axis = probes.patch_points([3.22, 1.0], [3.22, 0.0], 0.3)
  assert axis == 0 and dA == pytest.approx(0.25)
  np.testing.assert_allclose(pts, [[3.22, 0.125], [3.22, 0.375], [3.22, 0.625], [3.22, 0.875]])
  # 3-D: the face y = 0.5, a 0.4 m x 0.1 m rectangle at spacing 0.1 -> 4 x 1 cells
  pts, dA, axis = probes.patch_points([0.1, 0.5, 0.2], [0.5, 0.5, 0.3], 0.1)
  assert axis == 1 and pts.shape == (4, 3) and dA == pytest.approx(0.01)
  np.testing.assert_allclose(pts[:, 1], 0.5)
  np.testing.assert_allclose(sorted(pts[:, 0]), [0.15, 0.25, 0.35, 0.45])
  np.testing.assert_allclose(pts[:, 2], 0.25)
  # the midpoint rule integrates a linear pressure exactly: rho g (H - y) over [0, H]
  pts, dA, _ = probes.patch_points([1.0, 0.0], [1.0, 0.6], 0.0125)
  assert np.sum(1000 * 9.81 * (0.6 - pts[:, 1])) * dA == pytest.approx(0.5 * 1000 * 9.81 * 0.36)


def test_dry_points_read_zero_gauge_pressure_over_a_background_pressure():
  """Where no fluid is within 2 h (above the water, single-phase) a sensor reads 0 gauge
  pressure, whatever the background pressure: a force patch on the lid reads 0 and the
  wall's whole height the hydrostatic force (the t = 0 state, hydrostatic; with
  p_background = 1000 Pa the dry points read -1000 Pa before 2026-12-24)."""
  from sph2p_jax import api
  for p_bg in (0.0, 1000.0):
    sc = api.build({"scene": {"dp": 0.03, "tank": [0.3, 0.8],
                              "water": [{"origin": [0.0, 0.0], "size": [0.3, 0.6]}]},
                    "physics": {"p_background": p_bg}, "time": {"t_end": 0.1},
                    "probes": {"pressure": [{"name": "dry", "point": [0.3, 0.75]}],
                               "force": [{"name": "lid", "start": [0.0, 0.8], "end": [0.3, 0.8]},
                                         {"name": "wall", "start": [0.3, 0.0],
                                          "end": [0.3, 0.8]}]}})
    fns = probes.from_config(sc.config, sc.physics)
    got = {k: float(jax.jit(f)(sc.state)) for k, f in fns.items()}
    assert got["dry"] == 0.0 and got["lid"] == 0.0, (p_bg, got)
    assert got["wall"] == pytest.approx(0.5 * 1000 * 9.81 * 0.6 ** 2, rel=0.02), (p_bg, got)


def test_a_force_patch_empty_on_the_built_tank_is_refused():
  """Tank 0.31 m at dp 0.03 is built 0.30 m wide: a floor patch from 0.30 to 0.31 m has
  no length there."""
  from sph2p_jax import api
  raw = {"scene": {"dp": 0.03, "tank": [0.31, 0.8],
                   "water": [{"origin": [0.0, 0.0], "size": [0.3, 0.6]}]},
         "time": {"t_end": 0.1},
         "probes": {"force": [{"name": "F", "start": [0.30, 0.0], "end": [0.31, 0.0]}]}}
  sc = api.build(raw)
  with pytest.raises(config.ConfigError) as err:
    probes.from_config(sc.config, sc.physics)
  assert str(err.value) == ("probes.force[F]: the patch from [0.3, 0.0] to [0.31, 0.0] is "
                            "empty on the tank as built ([0.3, 0.81] m at dp = 0.03): make "
                            "it longer")
  with pytest.raises(ValueError, match="exactly one axis"):
    probes.patch_points([0.3, 0.0], [0.3, 0.0], 0.01)


def _still_tank(dim=2, **probe_lists):
  """A built tank (walls included) of 0.3 m still water, single-phase, dp 0.025: its
  probes from the config at t = 0 (hydrostatic densities)."""
  from sph2p_jax import api
  tank = [1.0, 0.6] if dim == 2 else [0.5, 0.25, 0.5]
  size = [1.0, 0.3] if dim == 2 else [0.5, 0.25, 0.3]
  sc = api.build({"scene": {"dim": dim, "dp": 0.025, "tank": tank,
                            "water": [{"origin": [0.0] * dim, "size": size}]},
                  "time": {"t_end": 0.1}, "probes": probe_lists})
  return {k: float(jax.jit(f)(sc.state)) for k, f in
          probes.from_config(sc.config, sc.physics).items()}


def test_a_level_gauge_at_or_beside_a_wall_reads_the_depth_single_phase():
  """0.3 m of still water, gauges on the left wall, 1 and 2 dp from it, mid-tank and on
  the right wall: each reads 0.30 m within dp / 4. The water fills only the kernel's
  part outside the walls (probes.water_fraction): before 2026-12-25 (fortieth session)
  the gauges on a wall read 0, 1 dp from one 0.237 m at dp 0.05."""
  xs = [0.0, 0.025, 0.05, 0.5, 1.0]
  got = _still_tank(level=[{"name": f"L{i}", "x": x} for i, x in enumerate(xs)])
  for i, x in enumerate(xs):
    assert got[f"L{i}"] == pytest.approx(0.3, abs=0.025 / 4), (x, got)


def test_a_pressure_sensor_above_the_water_reads_no_tension_single_phase():
  """Wall sensors 0.05 and 0.15 m above still water read 0 (the water below carried up
  to them hydrostatically read -491 and -1472 Pa before 2026-12-25); submerged ones read
  the hydrostatic pressure as before."""
  got = _still_tank(pressure=[{"name": n, "point": [1.0, y]} for n, y in
                              (("dry05", 0.35), ("dry15", 0.45), ("wet", 0.1))])
  assert got["dry05"] == 0.0 and got["dry15"] == 0.0, got
  assert got["wet"] == pytest.approx(1000 * 9.81 * 0.2, rel=0.03), got


def test_a_3d_level_gauge_stands_mid_tank_unless_placed():
  """In 3-D probes.level[].y places the gauge across the tank, mid-tank by default (it
  stood on the side wall y = 0 and read 0 before 2026-12-25); a 2-D gauge has no y."""
  got = _still_tank(3, level=[{"name": "mid", "x": 0.25}, {"name": "side", "x": 0.25,
                                                           "y": 0.0},
                               {"name": "corner", "x": 0.0, "y": 0.0}])
  assert got["mid"] == pytest.approx(0.3, abs=0.025 / 4), got
  assert got["side"] == pytest.approx(0.3, abs=0.025 / 4), got    # on the wall, too
  assert got["corner"] == pytest.approx(0.3, abs=0.025 / 4), got  # and in its corner
  raw = {"scene": {"dim": 3, "dp": 0.025, "tank": [0.5, 0.25, 0.5],
                   "water": [{"origin": [0.0] * 3, "size": [0.5, 0.25, 0.3]}]},
         "time": {"t_end": 0.1}, "probes": {"level": [{"name": "mid", "x": 0.25}]}}
  assert config.validate(raw)["probes"]["level"][0]["y"] == 0.125
  # a run stored before the key read its gauge at y = 0: resumed, it goes on reading there
  assert config.validate(config.stored(raw))["probes"]["level"][0]["y"] == 0.0
  with pytest.raises(config.ConfigError, match=r"probes.level\[H1\].y: is a 3-D gauge's"):
    config.load_scene(os.path.join(ROOT, "configs", "zhou1999_single_phase.toml"),
                      ['probes.level=[{name="H1", x=2.725, y=0.1}]'])
  raw["probes"]["level"][0]["y"] = 0.3
  with pytest.raises(config.ConfigError, match=r"probes.level\[mid\].y: 0.3 m is outside"):
    config.validate(raw)


def test_a_3d_level_probe_has_no_default_lateral_position():
  """y = 0 is the side wall: level_probe in 3-D is given its y (config: mid-tank)."""
  from sph2p_jax import api
  sc = api.build({"scene": {"dim": 3, "dp": 0.05, "tank": [0.4, 0.2, 0.3],
                            "water": [{"origin": [0.0] * 3, "size": [0.2, 0.2, 0.1]}]},
                  "time": {"t_end": 0.1}})
  with pytest.raises(ValueError, match="needs its lateral position y"):
    probes.level_probe(0.1, 0.3, 0.05, sc.physics)
  assert float(probes.level_probe(0.1, 0.3, 0.05, sc.physics, 0.1)(sc.state)) == \
      pytest.approx(0.1, abs=0.05 / 4)
