"""Wall models (walls.py): the still-water reading at a wall sensor, no gap in a flow, and
the adami wall pressure against its definition."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sph2p_jax import api
from sph2p_jax.physics import eos, kernel, params, walls
from sph2p_jax.numerics import neighbours, rhs
from sph2p_jax.measure import probes
from sph2p_jax.io import config
from sph2p_jax.io.scene import built_tank
from sph2p_jax.physics.state import AIR, BOUNDARY, FLUID, WATER, make_state

from helpers import physics_for, random_cloud, tiny_dam_break

DEPTH, P_HEIGHT = 0.6, 0.16
# The still tank is 0.3 m wide: at rest the width does not enter rho g (H - y_P), and
# 630 particles (two-phase) instead of 980 at 0.6 m cost a quarter less. Measured
# 2026-12-18 (code 29c7394), P / P_interpolated against P_REF after 0.4 s, two-phase
# dbc / mirror / adami: 0.3 m +0.8 / +0.7 / +0.1 %, 0.6 m +0.9 / +0.0 / +0.2 %;
# single-phase 0.3 m +0.6 / +0.3 / +0.6 %, 0.6 m +0.5 / +0.4 / +0.5 % (P).
WIDTH = 0.3
P_REF = 1000.0 * 9.81 * (DEPTH - P_HEIGHT)       # 4,316 Pa


def _still_tank(air: bool, model: str, method: str, dp=0.03):
  return {"scene": {"dp": dp, "tank": [WIDTH, 0.8], "air": air,
                    "water": [{"origin": [0.0, 0.0], "size": [WIDTH, DEPTH]}]},
          "walls": {"model": model},
          "physics": {"c_air_ratio": 4.0} if air else {},
          "time": {"t_end": 0.4},
          "probes": {"pressure": [{"name": "P", "point": [WIDTH, P_HEIGHT],
                                   "method": method}],
                     # the force on the impact wall's whole height and on the floor
                     "force": [{"name": "F", "start": [WIDTH, 0.0], "end": [WIDTH, 0.8]},
                               {"name": "F_floor", "start": [0.0, 0.0],
                                "end": [WIDTH, 0.0]}]}}


@pytest.mark.parametrize("model,air", [(m, a) for m in ("dbc", "mirror", "adami", "mdbc")
                                       for a in (False, True) if (m, a) != ("mdbc", True)])
def test_still_water_wall_sensor_reads_hydrostatic_pressure(model, air):
  """At rest the sensor on the wall reads rho g (H - y_P) within 2 %, with either
  reading, for every wall model, single- and two-phase; the force probes read the
  hydrostatic force on the wall, rho g H^2 / 2, and on the floor, rho g H L, within 2 %."""
  sc = api.build(_still_tank(air, model, "extrapolated"))
  fns = probes.from_config(sc.config, sc.physics)
  pt = probes.wall_offset_point([WIDTH, P_HEIGHT], [WIDTH, 0.8], sc.physics.h)
  amb = probes.ambient_point([WIDTH, 0.8], sc.physics) if air else None
  fns["P_interpolated"] = probes.pressure_probe(pt, sc.physics, amb, "interpolated")
  # the column rings at about 20 Hz (+-1 % at 0.4 s with alpha 0.02): sampled every
  # 0.025 s, the last 8 samples span four periods (every 0.05 s read one phase: +2.3 %)
  sol = api.simulate(sc, probes=fns, every=0.025)
  assert int(sol.health.cause) == 0 and sol.times[-1] == pytest.approx(0.4)
  for name in ("P", "P_interpolated"):
    p = np.asarray(sol.probes[name])[-8:].mean()
    assert p == pytest.approx(P_REF, rel=0.02), name
  # on a vertical wall the two readings are at the same height: equal at rest
  assert np.asarray(sol.probes["P"])[-8:].mean() == pytest.approx(
      np.asarray(sol.probes["P_interpolated"])[-8:].mean(), rel=0.02)
  for name, ref in (("F", 0.5 * 1000.0 * 9.81 * DEPTH ** 2),
                    ("F_floor", 1000.0 * 9.81 * DEPTH * WIDTH)):
    assert np.asarray(sol.probes[name])[-8:].mean() == pytest.approx(ref, rel=0.02), name


def _dam_break(model: str, air: bool, dp=0.02, t_end=0.35, h_factor=None):
  cfg = {"scene": {"dp": dp, "tank": [0.8, 0.5], "air": air,
                   "water": [{"origin": [0.0, 0.0], "size": [0.3, 0.3]}]},
         "walls": {"model": model, "slip": "free_slip"},
         "physics": {"c_air_ratio": 4.0} if air else {},
         "time": {"t_end": t_end}}
  if h_factor is not None:
    cfg["scene"]["h_factor"] = h_factor
  return cfg


# two-phase where the model allows it: the water meets the walls there as single-phase,
# the air besides; mdbc (single-phase only) at dp 0.02: over 0.5 s its front passed the
# impact wall's surface by at most 0.09 dp and the floor's by 0.05 dp (2026-12-24; 0.52
# dp past the wall without the floor at rho0, walls.py).
# Both at dp 0.025 (1,120 particles, half the time of 0.02). adami: its front passes the
# impact wall's surface by 0.14-0.15 dp (2026-12-23, with and without the fast-math
# compile; 0.38 dp at 0.02). The mirror wall at h = 1.5 dp, the smoothing length it was
# the default with (until 2026-12-17): its front stays 0.15-0.19 dp short of the surface
# (IEEE order / fast math; 0.08 dp short at dp 0.02). At the default h = 2 dp the mirror
# wall lets the front onto the first wall layer by round-off: 0.497 / 0.503 dp past the
# surface at dp 0.02 in IEEE order / with the fast-math compile on an AVX2 host
# (2026-12-23, the code before and after that day's rebuild), 0.597 dp at 0.025 (0.36 dp
# on the host of 2026-12-18, code ab64595): a margin no test can hold, and the model's
# known limit at h = 2 dp (docs/validation.md: it rings there).
@pytest.mark.parametrize("model,air,dp,h_factor", [("mirror", True, 0.025, 1.5),
                                                   ("adami", True, 0.025, None),
                                                   ("mdbc", False, 0.02, None)])
def test_wall_keeps_fluid_inside_without_a_gap(model, air, dp, h_factor):
  """A dam-break segment that reaches the far wall: every fluid particle stays inside the
  tank (short of the first wall layer, 0.5 dp outside), and the water on the floor and at
  the impact wall stays within 0.8 dp of them
  (at rest the lattice sits at 0.5 dp; DBC walls hold water about 1.5 h = 2.25 dp off)."""
  sc = api.build(_dam_break(model, air, dp, h_factor=h_factor))
  sol = api.simulate(sc, probes={}, every=0.05)
  assert int(sol.health.cause) == 0 and sol.times[-1] == pytest.approx(0.35)
  s = sol.state
  x = np.asarray(s.position)
  kind, phase = np.asarray(s.kind), np.asarray(s.phase)
  fluid = kind == FLUID
  water = fluid & (phase == WATER)
  # none reaches the first wall layer (0.5 dp outside the tank), onto which an impact
  # presses the water (at h = 2 dp the front passes the impact wall's surface by the
  # amounts above; at h = 1.5 dp under 0.25 dp)
  assert np.all(x[fluid] > -0.5 * dp)
  assert np.all(x[fluid, 0] < 0.8 + 0.5 * dp) and np.all(x[fluid, 1] < 0.5 + 0.5 * dp)
  floor_gap = x[water, 1].min()
  wall_gap = 0.8 - x[water, 0].max()
  assert floor_gap < 0.8 * dp
  assert wall_gap < 0.8 * dp              # the front has reached the right wall


def test_adami_wall_pressure_is_the_shepard_sum_of_each_phase():
  """walls.adami_pressure per wall particle against eq. 27 written out: a wall beside a
  water and an air block at rest gets the water's pressure carried to it from the water
  and the air's from the air, and none where no fluid of that phase is within 2 h; a
  wall with an acceleration a_w carries it with g - a_w."""
  st = random_cloud(n=150, seed=3)
  ph = physics_for(st, wall_model="adami")
  fields = eos.particle_fields(st, ph)
  per = rhs._per_particle(st, fields)
  s = neighbours.make_search(
      st.kind, np.asarray(st.position).min(0), np.asarray(st.position).max(0), ph.h,
      0.1 * ph.h, fmt="dense")
  idx = s.allocate(st.position).idx
  out = walls.adami_pressure(per, idx, ph, "dense", st.n)
  a_w = np.random.default_rng(0).normal(0.0, 5.0, (st.n, 2))
  out_a = walls.adami_pressure({**per, "aw": tuple(jnp.asarray(a_w[:, i]) for i in range(2))},
                               idx, ph, "dense", st.n)
  x, p, rho = np.asarray(st.position), np.asarray(fields.pressure), np.asarray(st.density)
  kind, air = np.asarray(st.kind), np.asarray(st.phase) == 1
  g = np.asarray(ph.gravity)
  checked = 0
  for w in np.flatnonzero(kind == 1):
    for phase_air, key, has in ((False, "p_wall", "has_wall"),
                                (True, "p_wall_air", "has_wall_air")):
      f = np.flatnonzero((kind == 0) & (air == phase_air))
      r = np.linalg.norm(x[f] - x[w], axis=1)
      wt = np.asarray(kernel.value(jnp.asarray(r), ph.h, 2)) * (r < 2 * ph.h)
      empty = wt.sum() <= walls.SHEPARD_MIN * float(kernel.value(jnp.zeros(()), ph.h, 2))
      assert bool(out[has][w]) == (not empty)
      if not empty:
        ref = np.sum(wt * (p[f] + rho[f] * ((x[w] - x[f]) @ g))) / wt.sum()
        assert float(out[key][w]) == pytest.approx(ref, rel=1e-9, abs=1e-9)
        # an accelerating wall (a sinusoidal block, physics/motion.py) carries the
        # pressure with g - a_w (eq. 27)
        ref_a = np.sum(wt * (p[f] + rho[f] * ((x[w] - x[f]) @ (g - a_w[w])))) / wt.sum()
        assert float(out_a[key][w]) == pytest.approx(ref_a, rel=1e-9, abs=1e-9)
        checked += 1
  assert checked > 10 and np.ptp(a_w @ g) > 0


def test_a_mirror_wall_carries_the_fluid_s_pressure_with_g_minus_its_acceleration():
  """walls.seen_by_fluid (mirror): a wall side takes the fluid side's pressure carried to
  it, p_w = p_f + rho_f (g - a_w) . (x_w - x_f) (eq. 27), with a_w the wall side's own
  acceleration whichever side of the pair it is on; without "aw" (no sinusoidal block)
  with g alone; fluid sides and wall-wall pairs keep their own pressure."""
  st = random_cloud(n=80, seed=5)
  ph = physics_for(st, wall_model="mirror")
  per = rhs._per_particle(st, eos.particle_fields(st, ph))
  rng = np.random.default_rng(1)
  a_w = rng.normal(0.0, 5.0, (st.n, 2))
  a, b = rng.integers(0, st.n, 400), rng.integers(0, st.n, 400)
  g = np.asarray(ph.gravity)
  x = np.asarray(st.position)
  r = x[a] - x[b]
  g_dot_r = jnp.asarray(r @ g)
  take = lambda d, i: {k: (tuple(c[i] for c in v) if isinstance(v, tuple) else v[i])
                       for k, v in d.items()}
  with_aw = {**per, "aw": tuple(jnp.asarray(a_w[:, i]) for i in range(2))}
  bd = np.asarray(st.kind) == BOUNDARY
  p, rho = np.asarray(per["p"]), np.asarray(per["rho"])
  for fields, acc in ((per, np.zeros_like(a_w)), (with_aw, a_w)):
    A, B = walls.seen_by_fluid(take(fields, a), take(fields, b), g_dot_r, ph)
    wall_b, wall_a = bd[b] & ~bd[a], bd[a] & ~bd[b]
    want_b = p[a] - rho[a] * np.sum((g - acc[b]) * r, axis=1)        # x_w - x_f = -r
    want_a = p[b] + rho[b] * np.sum((g - acc[a]) * r, axis=1)        # x_w - x_f = r
    np.testing.assert_allclose(np.asarray(B["p"])[wall_b], want_b[wall_b], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(A["p"])[wall_a], want_a[wall_a], rtol=1e-12)
    keep = ~wall_a & ~wall_b
    np.testing.assert_array_equal(np.asarray(A["p"])[keep], p[a][keep])
    np.testing.assert_array_equal(np.asarray(B["p"])[keep], p[b][keep])
    assert wall_a.sum() > 10 and wall_b.sum() > 10 and keep.sum() > 10


def test_adami_wall_pressure_has_a_finite_gradient_at_the_edge_of_the_support():
  """One water particle at the very edge of a wall particle's support (Shepard weight
  1e-23 of the peak): the wall counts it as no fluid (SHEPARD_MIN), and the gradient of
  the wall pressure with respect to every position is finite, in float32 as users run
  it (the denominator's square had underflowed: NaN through every two-phase rollout)."""
  st = make_state(np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.03]]), np.zeros((3, 2)),
                  np.full(3, 1000.0), np.full(3, 0.4), np.array([WATER] * 3),
                  np.array([1, 0, 0]), jnp.float32)
  ph = physics_for(st, dp=0.02, wall_model="adami")
  edge = 2.0 * ph.h * (1.0 - 1e-6)          # W / W(0) ~ 1e-23 there: W^2 underflows
  x0 = jnp.asarray([[0.0, 0.0], [edge, 0.0], [0.0, 0.5]], jnp.float32)

  def p_wall(x):
    s = st.replace(position=x)
    per = rhs._per_particle(s, eos.particle_fields(s, ph))
    pairs = jnp.asarray([[1, 2], [0, 2], [0, 1]])              # dense rows, all pairs
    out = walls.adami_pressure(per, pairs, ph, "dense", 3)
    return out["p_wall"][0], out["has_wall"][0]

  p, has = p_wall(x0)
  assert not bool(has) and float(p) == 0.0
  g = jax.grad(lambda x: p_wall(x)[0])(x0)
  assert bool(jnp.all(jnp.isfinite(g)))
  # a neighbour well inside the support is counted, and its gradient is finite too
  x1 = x0.at[1, 0].set(1.5 * ph.h)
  p, has = p_wall(x1)
  assert bool(has) and abs(float(p) - 1000.0 * 9.81 * 0.0) < 1.0   # same height: p_f
  assert bool(jnp.all(jnp.isfinite(jax.grad(lambda x: p_wall(x)[0])(x1))))


def test_sensor_on_a_tank_wall_follows_the_wall_that_is_built():
  """A tank side that is not whole spacings is built rounded (0.61 m at dp 0.03 is
  0.60 m); the probe the scene sets on that wall reads on the built wall: on a state
  whose densities are perturbed (so that the point matters) it equals the probe at
  x = 0.60 m and not the one at 0.61 m."""
  assert list(built_tank([3.22, 1.0], 0.03)) == pytest.approx([3.21, 0.99])
  assert list(probes.on_built_wall([3.22, 0.16], [3.22, 1.0], [3.21, 0.99])) == \
      pytest.approx([3.21, 0.16])
  assert list(probes.on_built_wall([2.0, 1.0], [3.22, 1.0], [3.21, 0.99])) == \
      pytest.approx([2.0, 0.99])
  cfg = _still_tank(False, "mirror", "extrapolated")
  cfg["scene"]["tank"] = [0.61, 0.8]
  cfg["scene"]["water"][0]["size"] = [0.61, DEPTH]
  cfg["probes"]["pressure"][0]["point"] = [0.61, P_HEIGHT]
  cfg["probes"]["force"] = []
  sc = api.build(cfg)
  rng = np.random.default_rng(0)
  st = sc.state.replace(density=sc.state.density * jnp.asarray(
      1.0 + 0.003 * rng.standard_normal(sc.state.n), sc.state.density.dtype))
  read = float(probes.from_config(sc.config, sc.physics)["P"](st))
  built = float(probes.pressure_probe(jnp.asarray([0.60, P_HEIGHT]), sc.physics)(st))
  nominal = float(probes.pressure_probe(jnp.asarray([0.61, P_HEIGHT]), sc.physics)(st))
  assert read == pytest.approx(built, rel=1e-6) and abs(built - nominal) > 1.0   # 4 Pa


# --- walls.confine: the tank's kinematic bound ----------------------------------------

def _confined(mode, lid=True):
  """Six particles of a 1.0 m x 0.5 m tank at dp 0.02 and their step through
  walls.confine: air beyond the right face moving out, air below the floor moving down,
  air inside, water beyond the right face, a wall particle outside, air above the lid."""
  x = np.array([[1.004, 0.2], [0.3, -0.003], [0.5, 0.25], [1.004, 0.1], [1.01, 0.2],
                [0.5, 0.499]])
  v = np.array([[3.0, 1.0], [0.5, -2.0], [1.0, -1.0], [3.0, 0.0], [0.0, 0.0],
                [0.0, 4.0]])
  phase = [AIR, AIR, AIR, WATER, WATER, AIR]
  kind = [FLUID] * 4 + [BOUNDARY, FLUID]
  st = make_state(x, v, np.ones(6), np.ones(6), phase, kind)
  # the clamp of Verlet and Symplectic (the kick-drift limits the kick instead: below)
  ph = params.make_physics(dim=2, dp=0.02, gravity=[0.0, -9.81], water_depth=0.3,
                           two_phase=True, confine=mode, tank=[1.0, 0.5], lid=lid,
                           scheme="verlet")
  prev = jnp.asarray(v[::-1].copy(), jnp.float32)
  new, _ = walls.bound(st, st.replace(velocity_prev=prev), ph)
  out = (new.position, new.velocity, new.velocity_prev)
  return [np.asarray(a) for a in out], x, v, np.asarray(prev)


def test_confine_puts_air_back_at_half_a_spacing_without_its_velocity_into_the_wall():
  """walls.confine = "air" (walls.bound): the air beyond a face (or nearer than dp / 2) is put at dp / 2
  and keeps only its velocity along the wall or away from it, in both Verlet levels; the
  water, the air inside and the wall particles are untouched; without a lid nothing is
  bounded upwards; "none" changes nothing and "all" bounds the water too."""
  (x, v, prev), x0, v0, prev0 = _confined("air")
  np.testing.assert_allclose(x[0], [0.99, 0.2], atol=1e-6)      # 1.0 - dp / 2
  np.testing.assert_allclose(v[0], [0.0, 1.0])
  np.testing.assert_allclose(x[1], [0.3, 0.01], atol=1e-6)       # dp / 2 above the floor
  np.testing.assert_allclose(v[1], [0.5, 0.0])
  np.testing.assert_allclose(x[5], [0.5, 0.49], atol=1e-6)       # under the lid
  np.testing.assert_allclose(v[5], [0.0, 0.0])
  for i in (2, 3, 4):                                             # inside, water, wall
    np.testing.assert_allclose(x[i], x0[i], atol=1e-7)
    np.testing.assert_allclose(v[i], v0[i])
  # the leapfrog's other level loses its velocity into the wall too
  np.testing.assert_allclose(prev0[[0, 5]], [[0.0, 4.0], [3.0, 1.0]])
  np.testing.assert_allclose(prev[0], [0.0, 4.0])       # into the right wall: x removed
  np.testing.assert_allclose(prev[5], [3.0, 0.0])       # into the lid: y removed
  np.testing.assert_allclose(prev[2], prev0[2])
  (x, v, _), _, _, _ = _confined("air", lid=False)
  np.testing.assert_allclose(x[5], x0[5], atol=1e-7)              # an open top
  np.testing.assert_allclose(v[5], v0[5])
  (x, v, prev), _, _, _ = _confined("none")
  np.testing.assert_allclose(x, x0, atol=1e-7)
  np.testing.assert_allclose(v, v0)
  (x, v, _), _, _, _ = _confined("all")
  np.testing.assert_allclose(x[3], [0.99, 0.1], atol=1e-6)
  np.testing.assert_allclose(v[3], [0.0, 0.0])
  np.testing.assert_allclose(x[4], x0[4], atol=1e-7)              # walls never move


def test_bound_counts_the_particles_it_puts_back():
  """walls.bound (the step's call): the number of particles it put back, 3 air of the
  six with "air" (the water beyond the face is not counted), 4 with "all", 0 with
  "none" and without a lid 2; a particle's own position is put at the bound."""
  x = np.array([[1.004, 0.2], [0.3, -0.003], [0.5, 0.25], [1.004, 0.1], [1.01, 0.2],
                [0.5, 0.499]])
  st = make_state(x, np.ones((6, 2)), np.ones(6), np.ones(6),
                  [AIR, AIR, AIR, WATER, WATER, AIR], [FLUID] * 4 + [BOUNDARY, FLUID])
  counts = {}
  for mode, lid in (("air", True), ("all", True), ("none", True), ("air", False)):
    ph = params.make_physics(dim=2, dp=0.02, gravity=[0.0, -9.81], water_depth=0.3,
                             two_phase=True, confine=mode, tank=[1.0, 0.5], lid=lid)
    new, n = walls.bound(st, st, ph)
    counts[mode, lid] = int(n)
    if (mode, lid) == ("air", True):
      np.testing.assert_allclose(np.asarray(new.position)[[0, 1, 5]],
                                 [[0.99, 0.2], [0.3, 0.01], [0.5, 0.49]], atol=1e-6)
  assert counts == {("air", True): 3, ("all", True): 4, ("none", True): 0,
                    ("air", False): 2}


def test_the_kick_drifts_bound_limits_the_kick_continuously():
  """walls.bound_kick (the kick-drift's bound): an air particle whose drift would cross
  the floor's bound (y = dp / 2) arrives on it, its velocity into the floor
  (y_bound - y) / dt; one on the bound stops; one whose drift ends inside keeps its kick
  (water too, with "air"); the limit is continuous in the position (a particle just short
  of the crossing and one just past it get velocities within the gap between them over
  dt); a step of dt = 0 limits nothing; and walls.bound under the kick-drift then puts
  back only the positions (a shift beyond the bound), its velocities left alone."""
  dt, lo = 1e-3, 0.01
  y = np.array([0.012, 0.01, 0.25, 0.012, 0.012 + 1e-6, 0.012 - 1e-6])
  v_y = np.array([-5.0, -1.0, -1.0, -5.0, -2.0005, -2.0005])
  x = np.stack([np.full(6, 0.5), y], axis=1)
  v = np.stack([np.full(6, 0.3), v_y], axis=1)
  st = make_state(x, v, np.ones(6), np.ones(6), [AIR, AIR, AIR, WATER, AIR, AIR],
                  [FLUID] * 6, jnp.float64)
  ph = params.make_physics(dim=2, dp=0.02, gravity=[0.0, -9.81], water_depth=0.3,
                           two_phase=True, confine="air", tank=[1.0, 0.5], lid=True,
                           scheme="kick_drift", dtype=jnp.float64)
  limited, n = walls.bound_kick(st, st.velocity, dt, ph)
  limited = np.asarray(limited)
  assert int(n) == 3                        # particles 0, 1 and 5 (whose drift crosses)
  np.testing.assert_allclose(limited[0], [0.3, (lo - 0.012) / dt])      # arrives on it
  np.testing.assert_allclose(limited[1], [0.3, 0.0])                    # on it: stops
  np.testing.assert_allclose(limited[[2, 3, 4]], v[[2, 3, 4]])          # inside; water
  # 0.012 + 1e-6 drifts to lo + 5e-7: kept; 0.012 - 1e-6 would cross: limited
  assert abs(limited[4, 1] - limited[5, 1]) <= 2e-6 / dt + 1e-9
  np.testing.assert_allclose(lo - (y[:2] + dt * limited[:2, 1]), 0.0, atol=1e-12)
  still, n0 = walls.bound_kick(st, st.velocity, 0.0, ph)
  assert int(n0) == 0 and np.array_equal(np.asarray(still), v)
  # walls.bound under the kick-drift: a position beyond the bound put back, velocity kept
  shifted = st.replace(position=st.position.at[0, 1].set(0.004), time=st.time + dt)
  new, nb = walls.bound(st, shifted, ph)
  assert int(nb) == 1 and float(new.position[0, 1]) == pytest.approx(lo)
  np.testing.assert_allclose(np.asarray(new.velocity), v)


def test_confine_needs_the_tank():
  with pytest.raises(ValueError, match="inner sizes"):
    params.make_physics(dim=2, dp=0.02, gravity=[0.0, -9.81], water_depth=0.3,
                        two_phase=True, confine="air")
  with pytest.raises(ValueError, match="confine must be one of"):
    params.make_physics(dim=2, dp=0.02, gravity=[0.0, -9.81], water_depth=0.3,
                        two_phase=True, confine="water", tank=[1.0, 0.5])


def _air_blown_at_the_wall(confine):
  """The tiny dam break's soft air (c_air = c_water = 28 m/s, the impedance form) blown
  at 10 m/s towards the impact wall, for 0.015 s; the largest distance [dp] of an air
  particle beyond the tank's inner faces at the end."""
  raw = tiny_dam_break(0.015, every=0.015, probes={},
                       physics={"c_air_ratio": 1.0, "pressure_form": "impedance"},
                       walls={"confine": confine})
  sc = api.build(config.validate(raw))
  air = (np.asarray(sc.state.kind) == FLUID) & (np.asarray(sc.state.phase) == AIR)
  v = np.asarray(sc.state.velocity).copy()
  v[air, 0] = 10.0
  v = jnp.asarray(v, sc.state.velocity.dtype)
  sol = api.simulate(sc, state=sc.state.replace(velocity=v, velocity_prev=v), every=0.015)
  assert int(sol.health.cause) == 0 and sol.times[-1] == pytest.approx(0.015)
  x = np.asarray(sol.state.position)[air]
  tank = built_tank(sc.spec.scene.tank, sc.spec.scene.dp)
  beyond = np.maximum(np.max(-x, axis=1), np.max(x - tank, axis=1))
  return beyond.max() / sc.spec.scene.dp, int(sol.health.confined)


def test_confine_holds_a_soft_air_that_the_wall_pressure_lets_into_the_walls():
  """Soft air at 10 m/s (a third of its sound speed) against a wall: the adami wall alone
  lets it 1.9 dp into the wall layers (of 4) in 0.015 s (2.8 dp in 0.02 s; measured at dp
  0.04, code 9ef5553); with walls.confine = "air" no air particle comes nearer a face
  than dp / 2, and the health record counts the particle-steps it put back."""
  beyond, confined = _air_blown_at_the_wall("none")
  assert beyond > 1.5 and confined == 0
  beyond, confined = _air_blown_at_the_wall("air")
  assert beyond <= -0.5 + 1e-4 and confined > 10


def test_ghost_nodes_mirror_each_wall_particle_across_the_faces_it_lies_beyond():
  """A wall particle below the floor is mirrored across the floor, one beside the right
  wall across it, one off the corner across both (the corner's point reflection); with
  an open top nothing is mirrored upwards."""
  faces = walls.wall_faces([0.8, 0.5], lid=True, dim=2)
  x = np.array([[0.3, -0.01], [0.3, -0.07], [0.83, 0.2], [-0.05, -0.03], [0.81, 0.53]])
  g = walls.ghost_nodes(x, faces)
  np.testing.assert_allclose(g, [[0.3, 0.01], [0.3, 0.07], [0.77, 0.2], [0.05, 0.03],
                                 [0.79, 0.47]], atol=1e-12)
  assert walls.wall_faces([0.8, 0.5], lid=False, dim=2) == (0.8, float("inf"))
  with pytest.raises(ValueError, match="inner sizes"):
    walls.wall_faces(None, lid=True, dim=2)


def _mdbc_tank(dp=0.02):
  """A single-phase tank at rest under mdbc: its state, physics and a search with the
  ghost nodes' rows."""
  sc = api.build({"scene": {"dp": dp, "tank": [0.4, 0.4],
                            "water": [{"origin": [0.0, 0.0], "size": [0.4, 0.3]}]},
                  "walls": {"model": "mdbc"}, "time": {"t_end": 0.1}})
  return sc, api.make_search(sc)


def test_mdbc_search_lists_the_fluid_around_each_ghost_node_and_nothing_else_changes():
  """The list of an mdbc scene holds, after the particles' rows, one row per wall
  particle listing exactly the fluid within 2h + skin of its ghost node (brute force);
  the particles' rows are those of the same search without ghosts."""
  sc, search = _mdbc_tank()
  st = sc.state
  nb = search.allocate(st.position)
  n, nf = st.n, search.fluid_rows
  assert nb.idx.shape[0] == n + (n - nf)
  x = np.asarray(st.position, float)
  kind = np.asarray(st.kind)
  g = np.asarray(search.ghosts)
  np.testing.assert_allclose(g, walls.ghost_nodes(x[nf:], sc.physics.wall_faces))
  reach = search.cutoff + search.skin          # 2h, and the skin
  idx = np.asarray(nb.idx)
  for i in range(0, n - nf, 7):
    listed = set(idx[n + i][idx[n + i] < n].tolist())
    d = np.linalg.norm(x - g[i], axis=1)
    assert listed == set(np.flatnonzero((d < reach) & (kind == FLUID)).tolist()), i
  plain = neighbours.make_search(st.kind, sc.lo, sc.hi, sc.physics.h, search.skin,
                                 fmt="dense", row_multiple=search.row_multiple)
  ref = np.asarray(plain.allocate(st.position).idx)
  for a in range(0, n, 5):
    assert set(idx[a][idx[a] < n].tolist()) == set(ref[a][ref[a] < n].tolist()), a
  # the compiled rebuild gives the allocation's rows
  rebuilt = jax.jit(search.rebuild)(st.position, nb)
  assert not neighbours.overflowed(rebuilt)
  for a in range(0, idx.shape[0], 11):
    assert set(np.asarray(rebuilt.idx[a]).tolist()) == set(idx[a].tolist()), a


def test_mdbc_density_is_first_order_the_fluid_density_carried_to_the_wall():
  """A fluid whose density grows linearly with height (the hydrostatic column to first
  order): each floor and side-wall particle takes the density of that line at its own
  position (the extrapolation of English et al. 2021 is exact for a linear field where
  the ghost's support is full), and a wall with no fluid near its ghost takes rho0."""
  sc, search = _mdbc_tank()
  st = sc.state
  nf, n = search.fluid_rows, st.n
  x = np.asarray(st.position, float)
  slope = -2.0                                    # kg/m^3 per m: denser below
  rho = np.where(np.asarray(st.kind) == FLUID, 1000.0 + slope * (x[:, 1] - 0.15), 1000.0)
  st = st.replace(density=jnp.asarray(rho, st.density.dtype),
                  mass=jnp.asarray(np.where(np.asarray(st.kind) == FLUID, rho * 0.02**2,
                                            np.asarray(st.mass)), st.mass.dtype))
  per = rhs._per_particle(st, eos.particle_fields(st, sc.physics))
  out = jax.jit(lambda per, idx: walls.mdbc_density(per, idx, sc.physics, n, nf))(
      per, search.allocate(st.position).idx)
  rho_w = np.asarray(out["rho_wall"])[nf:]
  xw = x[nf:]
  floor = (xw[:, 1] < 0) & (xw[:, 0] > 0.1) & (xw[:, 0] < 0.3)     # ghosts deep in water
  assert floor.sum() >= 20
  np.testing.assert_allclose(rho_w[floor], 1000.0 + slope * (xw[floor, 1] - 0.15),
                             rtol=2e-6)
  assert np.all(np.asarray(out["has_wall"])[nf:]) and not np.any(np.asarray(out["has_wall"])[:nf])
  lid = xw[:, 1] > 0.4 + 0.045                                  # ghosts in the empty top
  assert lid.sum() > 0 and np.all(rho_w[lid] == 1000.0)


def test_mdbc_is_refused_where_it_cannot_run():
  """Two-phase scenes, and lists without ghost rows, are refused with what to change."""
  with pytest.raises(config.ConfigError, match="single-phase"):
    config.validate({"scene": {"dp": 0.05, "tank": [0.4, 0.4], "air": True,
                               "water": [{"origin": [0, 0], "size": [0.2, 0.2]}]},
                     "walls": {"model": "mdbc"}, "time": {"t_end": 0.1}})
  with pytest.raises(config.ConfigError, match="sorted_cells dense"):
    config.validate({"scene": {"dp": 0.05, "tank": [0.4, 0.4],
                               "water": [{"origin": [0, 0], "size": [0.2, 0.2]}]},
                     "walls": {"model": "mdbc"},
                     "numerics": {"neighbour_format": "ordered_sparse"},
                     "time": {"t_end": 0.1}})
  with pytest.raises(ValueError, match="single-phase"):
    params.make_physics(dim=2, dp=0.05, gravity=(0, -9.81), water_depth=0.2,
                        two_phase=True, wall_model="mdbc", tank=(0.4, 0.4))
  sc, search = _mdbc_tank(dp=0.04)
  plain = neighbours.make_search(sc.state.kind, sc.lo, sc.hi, sc.physics.h, search.skin,
                                 fmt="dense")
  with pytest.raises(ValueError, match="ghost node"):
    rhs.rhs(sc.state, plain.allocate(sc.state.position).idx, sc.physics, "dense",
            plain.fluid_rows)


def test_mdbc_wall_density_has_a_finite_gradient():
  """The calibration differentiates rollouts: the mdbc density of wall particles whose
  ghosts have a full support, one cut by the water's edge, none (rho0), and only one
  particle at the very edge of the support has finite gradients with respect to every
  position. Wall particles under a block of water and beside a lone particle, their
  ghost rows written out (all fluid listed)."""
  dp = 0.02
  fx, fy = np.meshgrid((np.arange(8) + 0.5) * dp, (np.arange(4) + 0.5) * dp)
  fluid = np.stack([fx.ravel(), fy.ravel()], axis=1)            # 32 water particles
  wall = np.array([[0.08, -0.01], [0.17, -0.03], [0.95, -0.01]])  # full, cut, none
  # a fourth wall particle whose ghost (0.45, 0.01) has one water particle at the very
  # edge of its support (Shepard weight about 1e-23 of the peak: its square underflows)
  lone = np.array([[0.45 + 2.0 * 2.0 * dp * (1.0 - 1e-6), 0.01]])
  fluid = np.concatenate([fluid, lone])
  wall = np.concatenate([wall, [[0.45, -0.01]]])
  x = np.concatenate([fluid, wall])
  n, nf = len(x), len(fluid)
  rho = np.where(np.arange(n) < nf, 1002.0 - 5.0 * x[:, 1], 1000.0)   # denser below
  st = make_state(x, np.zeros_like(x), rho, rho * dp**2, np.full(n, WATER),
                  np.array([FLUID] * nf + [BOUNDARY] * 4), jnp.float32)
  ph = params.make_physics(dim=2, dp=dp, gravity=(0.0, -9.81), water_depth=0.08,
                           two_phase=False, wall_model="mdbc", tank=(1.0, 0.3))
  rows = np.full((n + 4, nf), n, np.int32)
  rows[n:] = np.arange(nf)                                        # every ghost: all fluid
  pairs = jnp.asarray(rows)

  def rho_wall(pos):
    s = st.replace(position=pos)
    per = rhs._per_particle(s, eos.particle_fields(s, ph))
    return walls.mdbc_density(per, pairs, ph, n, nf)["rho_wall"][nf:]

  rho = np.asarray(jax.jit(rho_wall)(st.position))
  assert rho[0] == pytest.approx(1002.0 + 5.0 * 0.01, rel=1e-5)    # the line at y = -0.01
  assert rho[1] > 1000.0 and rho[2] == 1000.0 and rho[3] == 1000.0  # cut; none; lone
  g = jax.jit(jax.jacrev(rho_wall))(st.position)         # [4 walls, N, 2]
  assert bool(jnp.all(jnp.isfinite(g)))
  assert float(jnp.max(jnp.abs(g[0, :nf]))) > 0.0        # the fluid moves the wall's density


def test_mdbc_small_matrix_inverse_and_determinant_are_numpys():
  """The 3 x 3 determinant and inverse that mdbc uses in 2-D (elementwise, walls._det and
  walls._inverse) agree with NumPy's on well-conditioned matrices, in float32."""
  rng = np.random.default_rng(1)
  A = np.eye(3) * 2.0 + 0.3 * rng.normal(size=(64, 3, 3))
  det = np.asarray(walls._det(jnp.asarray(A, jnp.float32)))
  inv = np.asarray(walls._inverse(jnp.asarray(A, jnp.float32)))
  np.testing.assert_allclose(det, np.linalg.det(A), rtol=1e-5)
  np.testing.assert_allclose(inv, np.linalg.inv(A), rtol=1e-4, atol=1e-5)


def test_mdbc_list_round_trips_through_a_checkpoint(tmp_path):
  """A checkpoint saves the mdbc list with its ghost rows and gives it back as it was
  (a resumed run goes on with the same list, bit for bit); the restored list updates as
  the original."""
  from sph2p_jax.io import checkpoint
  from sph2p_jax.numerics import health
  sc, search = _mdbc_tank(dp=0.04)
  st = sc.state
  nbrs = search.allocate(st.position)
  path = str(tmp_path / "checkpoint.h5")
  checkpoint.save(path, state=st, nbrs=nbrs, health=health.initial(0.0, st.density.dtype),
                  next_output=1, snapshots=0, config_toml="", stats={}, search=search)
  nb = checkpoint.to_neighbours(checkpoint.load(path), search)
  np.testing.assert_array_equal(np.asarray(nb.idx), np.asarray(nbrs.idx))
  np.testing.assert_array_equal(np.asarray(nb.reference_position),
                                np.asarray(nbrs.reference_position))
  moved = st.position + jnp.asarray(0.004 * (np.asarray(st.kind) == FLUID)[:, None],
                                    st.position.dtype)
  np.testing.assert_array_equal(np.asarray(search.update(moved, nb).idx),
                                np.asarray(search.update(moved, nbrs).idx))


@pytest.mark.parametrize("model,air", [("adami", False), ("adami", True), ("mdbc", False),
                                       ("dbc", False), ("mirror", False)])
def test_wall_values_are_what_the_wall_model_gives_the_walls(model, air):
  """rhs.wall_values (a snapshot's density and pressure): at rest the floor's first wall
  layer under the water carries the hydrostatic pressure rho g (H + dp / 2) within 2 %
  under adami and mdbc (mdbc through its density); the lid's walls, with no water near,
  read about nothing; dbc and mirror walls, and every fluid particle, keep their own."""
  sc = api.build(_still_tank(air, model, "extrapolated"))
  search = api.make_search(sc)
  st, ph = sc.state, sc.physics
  idx = search.allocate(st.position).idx
  density, pressure = jax.jit(rhs.wall_values, static_argnums=(3, 4))(
      st, idx, ph, search.format, search.fluid_rows)
  own = eos.particle_fields(st, ph)
  x, wall = np.asarray(st.position), np.asarray(st.kind) == BOUNDARY
  fluid = ~wall
  np.testing.assert_array_equal(np.asarray(density)[fluid], np.asarray(st.density)[fluid])
  # the EOS compiled and run op by op: float32 round-off of p = B ((rho/rho0)^7 - 1)
  close = lambda a, b: np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4,
                                                  atol=1.0)
  close(np.asarray(pressure)[fluid], np.asarray(own.pressure)[fluid])
  dp = sc.config["scene"]["dp"]
  floor = wall & (np.abs(x[:, 1] + dp / 2) < 1e-6) & (x[:, 0] > 0.05) & (x[:, 0] < WIDTH - 0.05)
  lid = wall & (x[:, 1] > built_tank([WIDTH, 0.8], dp)[1]) & (x[:, 0] > 0) & (x[:, 0] < WIDTH)
  assert floor.sum() >= 5 and lid.sum() >= 5
  if model in ("adami", "mdbc"):
    hydrostatic = 1000.0 * 9.81 * (DEPTH + dp / 2)
    np.testing.assert_allclose(np.asarray(pressure)[floor], hydrostatic, rtol=0.02)
    assert np.abs(np.asarray(pressure)[lid]).max() < 20.0          # air, or nothing
    if model == "mdbc":                 # the pressure is the EOS of the wall's density
      np.testing.assert_allclose(np.asarray(density)[floor],
                                 1000.0 * (1 + hydrostatic / float(ph.B)) ** (1 / 7),
                                 rtol=2e-4)
  else:
    np.testing.assert_array_equal(np.asarray(density), np.asarray(st.density))
    close(pressure, own.pressure)
