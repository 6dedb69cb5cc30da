"""The right-hand side against a plain NumPy double loop, and its conservation laws."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sph2p_jax.physics import continuity, eos, kernel
from sph2p_jax.numerics import neighbours
from sph2p_jax.numerics import rhs as rhs_mod
from sph2p_jax.numerics.rhs import rhs
from sph2p_jax.physics.state import AIR, BOUNDARY, FLUID

from helpers import physics_for, random_cloud


def numpy_rhs(st, ph):
  """Eq. 3-8 written out pair by pair, independently of the package's vectorised code."""
  x, v = np.asarray(st.position), np.asarray(st.velocity)
  rho, m = np.asarray(st.density), np.asarray(st.mass)
  phase, kind = np.asarray(st.phase), np.asarray(st.kind)
  n, h = len(rho), ph.h
  g = np.asarray(ph.gravity)
  air = (phase == AIR) & (kind == FLUID) & ph.two_phase
  B = np.where(air, float(ph.B_air), float(ph.B))
  rho0 = np.where(air, float(ph.rho0_air), float(ph.rho0_water))
  gam = np.where(air, float(ph.gamma_air), float(ph.gamma_water))
  c0 = np.where(air, float(ph.c0_air), float(ph.c0_water))
  rho_eos = np.where(kind == BOUNDARY, np.maximum(rho, float(ph.rho0_water)), rho)
  p = B * ((rho_eos / rho0) ** gam - 1)
  pcoh = float(ph.cohesion_pressure) if ph.two_phase else 0.0
  drho, acc = np.zeros(n), np.zeros_like(x)
  eta2 = 0.01 * h * h
  ad = kernel.normalisation(ph.dim, h)
  mirror = ph.wall_model in ("mirror", "adami")
  W = lambda r: ad * (1 - 0.5 * np.linalg.norm(r) / h) ** 4 * (2 * np.linalg.norm(r) / h + 1) \
      if np.linalg.norm(r) < 2 * h else 0.0
  # adami: each wall particle's pressure per phase, the W-weighted Shepard sum over the
  # fluid of that phase carried to it hydrostatically (Adami et al. 2012, eq. 27)
  p_wall = {}
  if ph.wall_model == "adami":
    for w in np.flatnonzero(kind == BOUNDARY):
      for ph_air in (False, True):
        f = [b for b in range(n) if kind[b] == FLUID and air[b] == ph_air]
        ws = np.array([W(x[w] - x[b]) for b in f])
        if ws.sum() > 0:
          p_wall[w, ph_air] = sum(wi * (p[b] + rho[b] * g @ (x[w] - x[b]))
                                  for wi, b in zip(ws, f)) / ws.sum()
  # antuono: the renormalised density gradient of each fluid particle over its own phase
  grad = np.zeros_like(x)
  if ph.diffusion == "antuono":
    for a in np.flatnonzero(kind == FLUID):
      M, gr = np.zeros((ph.dim, ph.dim)), np.zeros(ph.dim)
      for b in range(n):
        r = x[a] - x[b]
        q = np.linalg.norm(r) / h
        if b == a or kind[b] != FLUID or phase[b] != phase[a] or q >= 2:
          continue
        gW = ad * (-5 * q / h) * (1 - q / 2) ** 3 * r / (q * h)
        M += np.outer(x[b] - x[a], gW) * m[b] / rho[b]
        gr += (rho[b] - rho[a]) * gW * m[b] / rho[b]
      if np.linalg.det(M) > 0.05:
        grad[a] = np.linalg.solve(M, gr)
  for a in range(n):
    for b in range(n):
      if a == b or (kind[a] == BOUNDARY and kind[b] == BOUNDARY):
        continue
      r = x[a] - x[b]
      q = np.linalg.norm(r) / h
      if q >= 2:
        continue
      if mirror and kind[a] == BOUNDARY:
        continue                      # a mirror wall's density does not evolve
      gradW = ad * (-5 * q / h) * (1 - q / 2) ** 3 * r / (q * h)
      wall = kind[b] == BOUNDARY
      # what a sees at b: under the mirror model a copy of itself at rest at x_b, with
      # its pressure carried there hydrostatically (Adami et al. 2012)
      if mirror and wall:
        rho_b, m_b, v_b = rho[a], rho[a] * m[b] / rho[b], np.zeros_like(v[b])
        p_b, c_b, air_b = p[a] + rho[a] * g @ (x[b] - x[a]), c0[a], air[a]
        p_b = p_wall.get((b, bool(air[a])), p_b)
      else:
        rho_b, m_b, v_b, p_b, c_b, air_b = rho[b], m[b], v[b], p[b], c0[b], air[b]
      u = v[a] - v_b
      # "impedance": across phases the density follows u_a - u* (u* the interface
      # velocity of the linearised Riemann problem), the momentum the interface pressure
      across = ph.two_phase and ph.pressure_form == "impedance" and air[a] != air_b
      z_a, z_b = rho[a] * c0[a], rho_b * c_b
      w_a = 2 * z_b / (z_a + z_b) if across else 1.0
      drho[a] += w_a * rho[a] * m_b / rho_b * u @ gradW
      if kind[a] == FLUID and kind[b] == FLUID and phase[a] == phase[b]:
        if ph.diffusion == "fourtakas":
          rh = rho0[a] ** 2 * (g @ r) / (gam[a] * B[a])
        elif ph.diffusion == "antuono":
          rh = 0.5 * (grad[a] + grad[b]) @ r
        else:
          rh = 0.0
        cb = 0.5 * (c0[a] + c0[b])
        drho[a] += 2 * float(ph.delta) * h * m[b] * cb * ((rho[a] - rho[b] - rh) / rho[b]) * (r @ gradW) / (r @ r + eta2)
      if kind[a] == BOUNDARY:
        continue
      if across:
        P = 2 * (z_a * p_b + z_b * p[a]) / (z_a + z_b) / (rho[a] * rho_b)
      elif ph.pressure_form in ("interface", "impedance"):
        P = (p[a] + p_b) / (rho[a] * rho_b)
      else:
        P = p[a] / rho[a] ** 2 + p_b / rho_b ** 2
      ur = u @ r
      viscous = not (wall and ph.wall_slip == "free_slip")
      if (ur < 0 or ph.viscosity_form == "all_pairs") and viscous:
        mu = h * ur / (r @ r + eta2)
        al = lambda air_i: float(ph.visc_alpha_air) if air_i else float(ph.visc_alpha)
        if ph.two_phase and air[a] != air_b:
          ea, eb = al(air[a]) * c0[a] * rho[a], al(air_b) * c_b * rho_b
          P += -2 * ea * eb / ((ea + eb) * rho[a] * rho_b) * mu
        else:
          P += (-al(air[a]) * 0.5 * (c0[a] + c_b) * mu) / (0.5 * (rho[a] + rho_b))
      if air[a] and air_b:          # gas with gas, a mirror copy of gas included
        P -= 2 * pcoh / (rho[a] * rho_b)
      acc[a] += -m_b * P * gradW
  acc = np.where((kind == FLUID)[:, None], acc + g, 0.0)
  return drho, acc


def _pairs(st, ph, fmt="ordered_sparse"):
  x = np.asarray(st.position)
  s = neighbours.make_search(st.kind, x.min(0), x.max(0), ph.h, 0.1 * ph.h, fmt=fmt)
  return s.allocate(st.position).idx, s.each_pair_once


@pytest.mark.parametrize("opts", [
    dict(), dict(pressure_form="printed", diffusion="molteni"), dict(gas_alpha=2.0),
    dict(visc_alpha_air=0.01),
    dict(two_phase=False), dict(wall_model="mirror"),
    dict(wall_model="mirror", wall_slip="free_slip", c_air_ratio=4.0),
    dict(wall_model="mirror", gas_alpha=2.0),
    dict(wall_model="mirror", two_phase=False, pressure_form="printed"),
    dict(viscosity_form="all_pairs"),
    dict(wall_model="mirror", wall_slip="free_slip", viscosity_form="all_pairs",
         visc_alpha_air=0.01),
    dict(wall_model="adami"), dict(wall_model="adami", two_phase=False),
    dict(diffusion="antuono"), dict(diffusion="antuono", wall_model="adami",
                                    two_phase=False),
    dict(pressure_form="impedance"), dict(pressure_form="impedance", wall_model="dbc"),
    dict(pressure_form="impedance", wall_model="adami", c_air_ratio=1.0, gas_alpha=2.0)])
def test_matches_numpy_double_loop(opts):
  st = random_cloud(n=90, seed=5)
  if opts.get("two_phase") is False:
    st = st.replace(phase=jnp.zeros_like(st.phase))
  ph = physics_for(st, **opts)
  pairs, once = _pairs(st, ph)
  d = jax.jit(rhs, static_argnums=3)(st, pairs, ph, once)
  drho, acc = numpy_rhs(st, ph)
  scale_rho = np.max(np.abs(drho))
  np.testing.assert_allclose(np.asarray(d.drho_dt), drho, atol=1e-9 * scale_rho, rtol=1e-8)
  np.testing.assert_allclose(np.asarray(d.accel), acc, atol=1e-9 * np.max(np.abs(acc)), rtol=1e-8)


# mirror: its pair terms are adami's less the wall-pressure pass (the NumPy loop covers both)
@pytest.mark.parametrize("wall_model", ["dbc", "adami"])
@pytest.mark.parametrize("layout", ["sparse", "dense"])
def test_layouts_agree_with_ordered_sparse(layout, wall_model):
  st = random_cloud(n=200, seed=6)
  ph = physics_for(st, gas_alpha=1.0, wall_model=wall_model,
                   diffusion="antuono" if wall_model == "adami" else "fourtakas")
  f = jax.jit(rhs, static_argnums=3)             # eager: 9 s a case, jitted 3 s
  d1 = f(st, _pairs(st, ph, "ordered_sparse")[0], ph, "ordered_sparse")
  d2 = f(st, _pairs(st, ph, layout)[0], ph, layout)
  np.testing.assert_allclose(d1.accel, d2.accel, rtol=1e-10, atol=1e-8)
  np.testing.assert_allclose(d1.drho_dt, d2.drho_dt, rtol=1e-10, atol=1e-6)
  np.testing.assert_allclose(d1.dt_max, d2.dt_max, rtol=1e-12)


@pytest.mark.parametrize("two_phase", [False, True])
@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_momentum_conserved_over_100_steps(two_phase, dtype):
  """No walls: over exactly 100 healthy steps (the default kick-drift) the total momentum
  changes by the impulse of gravity to round-off, and the mass is fixed.

  Gravity is on because the gas correction's p_coh is proportional to |g| (zero without
  it). The layout is "dense", the configuration's default, where each pair is evaluated
  from both sides: the sum cancels only if every pair term is symmetric in (a, b) (an
  asymmetry of 1e-3 in the pressure term gives 3e-5 single-phase, 8e-3 two-phase). In
  "ordered_sparse" it cancels by construction. This free cloud is healthy for 100 steps
  with margin; left to run, the two-phase cloud fails the density band near step 2,000
  (the leapfrog amplifying the air's density diffusion, docs/stability.md), which is why
  the test runs one chunk of 100 steps and checks the health record.
  """
  from sph2p_jax.numerics import health, integrator
  st = random_cloud(n=144, seed=7, two_phase=two_phase, boundary=False, dtype=dtype, speed=0.3)
  g = np.asarray([0.0, -9.81])
  ph = physics_for(st, gravity=g.tolist(), gas_alpha=1.0 if two_phase else 0.0)
  assert (float(ph.cohesion_pressure) > 400.0) == two_phase
  x = np.asarray(st.position)
  s = neighbours.make_search(st.kind, x.min(0) - 1, x.max(0) + 1, ph.h, 0.3 * ph.h,
                             fmt="dense")
  lim = health.Limits(lo=(-5.0, -5.0), hi=(5.0, 5.0))       # the default density bands
  chunk = integrator.make_chunk(s, 100, lim)
  out, nbrs, hl = chunk(st, s.allocate(st.position), health.initial(1.0, dtype), ph)
  assert int(hl.cause) == 0, health.describe(int(hl.cause))
  assert int(out.step) == 100 and not neighbours.overflowed(nbrs)
  assert 0.0 < float(out.time) < 1.0                         # the target did not cut it short
  m = np.asarray(st.mass, float)
  mom0 = np.sum(m[:, None] * np.asarray(st.velocity, float), axis=0)
  mom1 = np.sum(np.asarray(out.mass, float)[:, None] * np.asarray(out.velocity, float), axis=0)
  # the kick-drift's velocities (the default scheme) are those of t - dt_last / 2:
  # the sum of its kicks is M g (t - dt_last / 2)
  assert ph.scheme == "kick_drift"
  impulse = m.sum() * g * (float(out.time) - 0.5 * float(out.dt_prev))
  scale = np.sum(m * np.linalg.norm(np.asarray(st.velocity, float), axis=1))
  eps = 1e-14 if dtype == jnp.float64 else 1e-6     # measured 4e-16 and 2e-7
  assert np.max(np.abs(mom1 - mom0 - impulse)) < eps * scale
  assert np.array_equal(np.asarray(out.mass), np.asarray(st.mass))
  assert float(np.max(np.abs(np.asarray(out.velocity) - np.asarray(st.velocity)))) > 0.5  # moved


def test_gas_alpha_zero_is_exactly_uncorrected():
  st = random_cloud(n=150, seed=8)
  ph0 = physics_for(st, gas_alpha=0.0)
  pairs, once = _pairs(st, ph0)
  d0 = rhs(st, pairs, ph0, once)
  d1 = rhs(st, pairs, ph0.replace(gas_alpha=jnp.asarray(1.0)), once)
  # a run with the term compiled in but alpha = 0 equals the uncorrected model bit for bit
  water_only = rhs(st, pairs, ph0.replace(two_phase=True), once)
  assert np.array_equal(np.asarray(d0.accel), np.asarray(water_only.accel))
  air = np.asarray((st.phase == AIR) & (st.kind == FLUID))
  diff = np.abs(np.asarray(d1.accel) - np.asarray(d0.accel)).max(axis=1)
  assert diff[air].max() > 1.0 and diff[~air].max() == 0.0  # acts on gas from gas only


def test_rhs_is_differentiable_in_coefficients():
  st = random_cloud(n=100, seed=9)
  ph = physics_for(st, gas_alpha=0.5)
  pairs, once = _pairs(st, ph)
  def f(alpha, delta):
    d = rhs(st, pairs, ph.replace(gas_alpha=alpha, delta=delta), once)
    return jnp.sum(d.accel**2) + jnp.sum(d.drho_dt**2)
  g = jax.grad(f, argnums=(0, 1))(jnp.asarray(0.5), jnp.asarray(0.1))
  eps = 1e-5
  fd = (f(0.5 + eps, 0.1) - f(0.5 - eps, 0.1)) / (2 * eps)
  assert float(g[0]) == pytest.approx(float(fd), rel=1e-5)
  fd = (f(0.5, 0.1 + eps) - f(0.5, 0.1 - eps)) / (2 * eps)
  assert float(g[1]) == pytest.approx(float(fd), rel=1e-5)


@pytest.mark.parametrize("two_phase", [False, True])
def test_viscosity_forms_dissipate_and_all_pairs_damps_receding_pairs(two_phase):
  """With the pressure term switched off (every density at rest, no gravity), the power
  of the accelerations, sum_a m_a u_a . a_a, is the viscous dissipation: negative under
  both forms, and under "all_pairs" more negative by the receding pairs' share, which
  "monaghan" leaves out. A cloud that only expands (u = x - x_centre: every pair
  recedes) feels no viscosity under "monaghan" and is decelerated under "all_pairs"."""
  st = random_cloud(n=144, seed=11, two_phase=two_phase, boundary=False, speed=0.5)
  rho0 = np.where(np.asarray(st.phase) == AIR, 1.29, 1000.0)
  st = st.replace(density=jnp.asarray(rho0, st.density.dtype))
  power = {}
  for form in ("monaghan", "all_pairs"):
    ph = physics_for(st, gravity=[0.0, 0.0], viscosity_form=form, two_phase=two_phase)
    d = jax.jit(rhs, static_argnums=3)(st, _pairs(st, ph)[0], ph, "ordered_sparse")
    power[form] = float(jnp.sum(st.mass[:, None] * st.velocity * d.accel))
  assert power["monaghan"] < 0
  assert power["all_pairs"] < 1.3 * power["monaghan"]       # the receding half adds

  centre = jnp.mean(st.position, axis=0)
  grow = st.replace(velocity=st.position - centre)
  for form, moving in (("monaghan", False), ("all_pairs", True)):
    ph = physics_for(grow, gravity=[0.0, 0.0], viscosity_form=form, two_phase=two_phase)
    acc = jax.jit(rhs, static_argnums=3)(grow, _pairs(grow, ph)[0], ph, "ordered_sparse").accel
    p = float(jnp.sum(grow.mass[:, None] * grow.velocity * acc))
    if moving:
      assert p < 0
    else:
      assert p == 0.0


def test_antuono_diffusion_leaves_a_linear_density_field_alone_at_a_cut_support():
  """A block of water at rest with a linear, non-hydrostatic density field: the
  renormalised gradient is the field's gradient at every particle, edges and corners
  included, so the "antuono" diffusion adds nothing; Molteni's form (Fourtakas' without
  gravity) diffuses it where the support is cut (the block's edges), as beside a wall."""
  st = random_cloud(n=144, seed=2, two_phase=False, boundary=False, speed=0.0)
  grid = (np.stack(np.meshgrid(np.arange(12), np.arange(12), indexing="ij"), -1)
          .reshape(-1, 2) + 0.5) * 0.02
  G = np.array([3.0, -2.0])                     # kg/m^4, not hydrostatic
  st = st.replace(position=jnp.asarray(grid), velocity=jnp.zeros_like(st.velocity),
                  density=jnp.asarray(1000.0 + grid @ G))
  pairs, _ = _pairs(st, physics_for(st), "dense")
  rates = {}
  for form in ("antuono", "molteni"):      # without gravity Fourtakas is Molteni
    ph = physics_for(st, diffusion=form, gravity=[0.0, 0.0], u_max=2.0)
    if form == "antuono":
      per = rhs_mod._per_particle(st, eos.particle_fields(st, ph))
      grad = np.stack(continuity.density_gradient(per, pairs, "dense", st.n, ph), -1)
      np.testing.assert_allclose(grad, np.broadcast_to(G, grad.shape), rtol=1e-9)
    f = jax.jit(rhs, static_argnums=3)
    on = f(st, pairs, ph, "dense").drho_dt
    off = f(st, pairs, ph.replace(delta=jnp.asarray(0.0)), "dense").drho_dt
    rates[form] = np.asarray(on - off)
  scale = np.abs(rates["molteni"]).max()
  assert scale > 1.0                             # kg/m^3/s at the block's edges
  assert np.abs(rates["antuono"]).max() < 1e-9 * scale


@pytest.mark.parametrize("form,conserved", [("interface", True), ("impedance", True),
                                            ("printed", False)])
def test_pressure_work_balances_internal_energy(form, conserved):
  """Without walls, viscosity, diffusion and gas correction, the pair pressure forces
  and eq. 3 exchange energy exactly: d/dt (kinetic + internal) = sum_a m_a (u_a . a_a +
  p_a / rho_a^2 drho_a/dt) = 0 (gravity left out), for the "interface" form with the
  volume form of eq. 3 and for the "impedance" form with its interface weights
  (continuity.interface_weights); the paper's printed form is not conjugate to eq. 3's
  volume form and must show the imbalance. Two-phase cloud with real-air and water
  particles side by side, float64."""
  st = random_cloud(n=144, seed=11, two_phase=True, boundary=False, speed=0.5)
  ph = physics_for(st, gravity=[0.0, 0.0], pressure_form=form, visc_alpha=0.0,
                   delta=0.0, gas_alpha=0.0)
  pairs, once = _pairs(st, ph)
  d = jax.jit(rhs, static_argnums=3)(st, pairs, ph, once)
  p = np.asarray(eos.particle_fields(st, ph).pressure)
  m, rho = np.asarray(st.mass), np.asarray(st.density)
  kinetic = np.sum(m * np.sum(np.asarray(st.velocity) * np.asarray(d.accel), axis=1))
  internal = np.sum(m * p / rho**2 * np.asarray(d.drho_dt))
  scale = np.sum(np.abs(m * p / rho**2 * np.asarray(d.drho_dt)))
  imbalance = abs(kinetic + internal) / scale
  if conserved:
    assert imbalance < 1e-12
  else:
    assert imbalance > 1e-3


@pytest.mark.parametrize("opts", [
    dict(wall_model="adami", diffusion="antuono", shifting="air"),
    dict(wall_model="mirror", pressure_form="impedance", c_air_ratio=1.0),
    dict(wall_model="dbc")])
def test_fluid_rows_alone_give_the_same_rates(opts):
  """A scene's particles are the fluid first, then the walls (scene.build): the dense
  pair loop over the fluid rows alone and the adami pass over the wall rows alone give
  the rates of the whole list to round-off (DBC walls keep every row: their density
  evolves). float64: in float32 XLA fuses the two programs differently and the sums
  part in their last bits (1e-4 relative measured)."""
  from sph2p_jax import api
  from sph2p_jax.io import config
  from helpers import tiny_dam_break
  phys = {"pressure_form": opts.get("pressure_form", "interface"),
          "diffusion": opts.get("diffusion", "fourtakas"),
          "shifting": opts.get("shifting", "none")}
  if "c_air_ratio" in opts:
    phys["c_air_ratio"] = opts["c_air_ratio"]
  raw = tiny_dam_break(0.01, scene={"dp": 0.02}, physics=phys,
                       walls={"model": opts["wall_model"]},
                       numerics={"precision": "float64"})
  sc = api.build(config.validate(raw))
  search = api.make_search(sc)
  nf = int(np.sum(np.asarray(sc.state.kind) == FLUID))
  assert search.format == "dense" and search.fluid_rows == nf < sc.state.n
  st = sc.state.replace(velocity=sc.state.velocity + 0.3 * jnp.sin(
      7.0 * sc.state.position[:, ::-1]) * (sc.state.kind == FLUID)[:, None])
  pairs = search.allocate(st.position).idx
  f = jax.jit(rhs, static_argnums=(3, 4))
  whole = f(st, pairs, sc.physics, "dense", None)
  rows = f(st, pairs, sc.physics, "dense", nf)
  for a, b in ((whole.drho_dt, rows.drho_dt), (whole.accel, rows.accel),
               (whole.dt_max, rows.dt_max)):
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == np.float64
    np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * np.max(np.abs(a)))
  assert float(jnp.max(jnp.abs(whole.accel))) > 1.0
  assert float(jnp.max(jnp.abs(whole.drho_dt))) > 1.0


def test_fluid_rows_of_and_a_reordered_state():
  from sph2p_jax.numerics import driver, health
  assert neighbours.fluid_rows_of(np.array([FLUID, FLUID, BOUNDARY])) == 2
  assert neighbours.fluid_rows_of(np.array([FLUID, BOUNDARY, FLUID])) is None
  assert neighbours.fluid_rows_of(np.array([FLUID, FLUID])) is None
  st = random_cloud(n=200, seed=3)          # kinds interleaved: the whole list is used
  ph = physics_for(st)
  x = np.asarray(st.position)
  s = neighbours.make_search(st.kind, x.min(0), x.max(0), ph.h, 0.1 * ph.h, fmt="dense")
  assert s.fluid_rows is None
  order = np.argsort(np.asarray(st.kind) == BOUNDARY, kind="stable")
  sorted_st = jax.tree.map(lambda v: v[order] if getattr(v, "ndim", 0) else v, st)
  s2 = neighbours.make_search(sorted_st.kind, x.min(0), x.max(0), ph.h, 0.1 * ph.h,
                              fmt="dense")
  assert s2.fluid_rows == int(np.sum(np.asarray(st.kind) == FLUID))
  runner = driver.Runner(ph, s2, health.Limits(lo=(-5.0, -5.0), hi=(5.0, 5.0)))
  with pytest.raises(ValueError, match="another order"):
    runner.allocate(st)
  runner.allocate(sorted_st)


@pytest.mark.parametrize("extra", [0, 3, 8])
def test_two_phase_rows_in_groups_of_eight_sum_the_pairs_of_whole_rows(extra, monkeypatch):
  """On the CPU the two-phase dense loop takes a row's slots in groups of 8
  (reductions.ROW_LANES, the row padded to a multiple of 8): the same rates as whole
  rows at any width, to round-off; the single-phase loop keeps its rows whole."""
  from sph2p_jax.numerics import reductions
  st = random_cloud(n=200, seed=6)
  ph = physics_for(st, gas_alpha=1.0, wall_model="adami")
  x = np.asarray(st.position)
  s = neighbours.make_search(st.kind, x.min(0), x.max(0), ph.h, 0.1 * ph.h, fmt="dense")
  idx = s.allocate(st.position, extra_capacity=extra).idx
  assert reductions.row_groups(True, "cpu") == 8 and reductions.row_groups(False, "cpu") is None
  assert reductions.row_groups(True, "gpu") is None
  grouped = jax.jit(lambda st, i: rhs(st, i, ph, "dense", s.fluid_rows))(st, idx)
  monkeypatch.setattr(reductions, "ROW_LANES", None)
  whole = jax.jit(lambda st, i: rhs(st, i, ph, "dense", s.fluid_rows))(st, idx)
  np.testing.assert_allclose(grouped.accel, whole.accel, rtol=1e-12, atol=1e-9)
  np.testing.assert_allclose(grouped.drho_dt, whole.drho_dt, rtol=1e-12, atol=1e-7)
  assert float(grouped.dt_max) == float(whole.dt_max)
  assert float(jnp.max(jnp.abs(whole.accel))) > 1.0       # not a trivial comparison


@pytest.mark.parametrize("opts", [
    dict(wall_model="adami", diffusion="antuono", shifting="air"),
    dict(wall_model="mdbc", air=False),
    dict(wall_model="dbc"),
    dict(wall_model="mirror", pressure_form="impedance", c_air_ratio=1.0)])
def test_split_passes_give_the_density_rate_at_other_velocities(opts):
  """rhs.split_rhs (the kick-drift scheme's two passes): the first gives rhs's rates,
  the density rate at other velocities is that of rhs at those velocities (eq. 3 is
  linear in them, eq. 4 and the wall pass do not depend on them), to round-off in
  float64 (the scene's dense rows of the fluid, then the walls)."""
  from sph2p_jax import api
  from sph2p_jax.io import config
  from helpers import tiny_dam_break
  phys = {"pressure_form": opts.get("pressure_form", "interface"),
          "diffusion": opts.get("diffusion", "fourtakas"),
          "shifting": opts.get("shifting", "none")}
  if "c_air_ratio" in opts:
    phys["c_air_ratio"] = opts["c_air_ratio"]
  raw = tiny_dam_break(0.01, scene={"dp": 0.02, "air": opts.get("air", True)},
                       physics=phys, walls={"model": opts["wall_model"]},
                       numerics={"precision": "float64"})
  sc = api.build(config.validate(raw))
  search = api.make_search(sc)
  fluid = (sc.state.kind == FLUID)[:, None]
  wave = lambda k: 0.3 * jnp.sin(k * sc.state.position[:, ::-1]) * fluid
  st = sc.state.replace(velocity=sc.state.velocity + wave(7.0))
  pairs = search.allocate(st.position).idx
  args = (physics := sc.physics, search.format, search.fluid_rows)
  whole = jax.jit(lambda s: rhs(s, pairs, *args))
  other = st.velocity + wave(11.0)

  @jax.jit
  def split(s, v):
    d, drho_dt = rhs_mod.split_rhs(s, pairs, *args)
    return d, drho_dt(s.velocity), drho_dt(v)

  d, own, moved = split(st, other)
  ref, ref_moved = whole(st), whole(st.replace(velocity=other))
  close = lambda a, b: np.testing.assert_allclose(
      np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-12 * float(jnp.max(jnp.abs(b))))
  close(d.accel, ref.accel)
  close(d.dt_max, ref.dt_max)
  close(d.drho_dt, ref.drho_dt)
  close(own, ref.drho_dt)
  close(moved, ref_moved.drho_dt)
  if physics.shifting != "none":
    for a, b in ((d.grad_c, ref.grad_c), (d.div_r, ref.div_r), (d.grad_wall, ref.grad_wall)):
      close(a, b)
  # the velocities matter: the two continuity rates differ by much more than round-off
  assert float(jnp.max(jnp.abs(moved - own))) > 1e-3 * float(jnp.max(jnp.abs(own)))
