import jax.numpy as jnp
import numpy as np
import pytest

from sph2p_jax.physics import eos
from sph2p_jax.physics.params import make_physics


def test_round_trip_both_phases():
  B = 84000.0
  for rho0, gamma in ((1000.0, 7.0), (1.29, 1.4)):
    rho = jnp.linspace(0.9 * rho0, 1.1 * rho0, 21, dtype=jnp.float64)
    p = eos.tait_pressure(rho, rho0, B, gamma, 100.0)
    back = eos.density_from_pressure(p, rho0, B, gamma, 100.0)
    np.testing.assert_allclose(back, rho, rtol=1e-12)
    assert float(eos.tait_pressure(jnp.asarray(rho0), rho0, B, gamma, 100.0)) == pytest.approx(100.0)


def test_equal_stiffness_rule():
  ph = make_physics(dim=2, dp=0.02, gravity=[0, -9.81], water_depth=0.6, two_phase=True,
                    c_air_rule="equal_b", dtype=jnp.float64)
  c_l = 10 * 2 * np.sqrt(9.81 * 0.6)   # 10 U_max, the default U_max = 2 sqrt(g L)
  assert float(ph.c0_water) == pytest.approx(c_l)
  B_w = eos.stiffness(1000.0, float(ph.c0_water), 7.0)
  B_a = eos.stiffness(1.29, float(ph.c0_air), 1.4)
  assert B_a == pytest.approx(B_w, rel=1e-12)
  assert float(ph.B) == pytest.approx(B_w)
  assert float(ph.c0_air) / float(ph.c0_water) == pytest.approx(12.45, rel=2e-3)


def test_sound_speed_is_derivative_of_pressure():
  B, rho0, gamma = 5e4, 1000.0, 7.0
  rho = 1013.0
  d = 1e-4
  dpdrho = (eos.tait_pressure(rho + d, rho0, B, gamma) - eos.tait_pressure(rho - d, rho0, B, gamma)) / (2 * d)
  assert float(eos.sound_speed(jnp.asarray(rho), rho0, B, gamma)) ** 2 == pytest.approx(float(dpdrho), rel=1e-8)


def test_cohesion_zero_at_zero_alpha():
  assert float(eos.cohesion_pressure(0.0, 1000.0, 9.81, 0.03)) == 0.0
  assert float(eos.cohesion_pressure(1.0, 1000.0, 9.81, 0.03)) == pytest.approx(1.5 * 1000 * 9.81 * 0.03)


def test_water_sound_speed_rule_uses_u_max():
  assert eos.water_sound_speed(9.81, 0.6, u_max=10.0) == pytest.approx(100.0)
  assert eos.water_sound_speed(9.81, 0.6) == pytest.approx(10 * np.sqrt(9.81 * 0.6))


def test_air_sound_speed_ratio_sets_its_own_stiffness():
  ph = make_physics(dim=2, dp=0.02, gravity=[0, -9.81], water_depth=0.6, two_phase=True,
                    c_air_ratio=4.0, dtype=jnp.float64)
  c_l = 10 * 2 * np.sqrt(9.81 * 0.6)   # 10 U_max, the default U_max = 2 sqrt(g L)
  assert float(ph.c0_air) == pytest.approx(4.0 * c_l, rel=1e-12)
  assert float(ph.B_air) == pytest.approx(1.29 * (4.0 * c_l) ** 2 / 1.4, rel=1e-12)
  assert float(ph.B) == pytest.approx(1000.0 * c_l**2 / 7.0, rel=1e-12)
  equal = make_physics(dim=2, dp=0.02, gravity=[0, -9.81], water_depth=0.6, two_phase=True,
                       c_air_rule="equal_b", dtype=jnp.float64)
  assert float(equal.B_air) == pytest.approx(float(equal.B), rel=1e-12)
  with pytest.raises(ValueError, match="c_air_ratio"):
    make_physics(dim=2, dp=0.02, gravity=[0, -9.81], water_depth=0.6, two_phase=True,
                 c_air_ratio=0.0)


def test_ideal_gas_air_is_real_air_whatever_the_water_sound_speed():
  for c_coef, rule in ((10.0, "ideal_gas"), (20.0, None)):    # None: the default
    ph = make_physics(dim=2, dp=0.02, gravity=[0, -9.81], water_depth=0.6, two_phase=True,
                      c_coef=c_coef, c_air_rule=rule, dtype=jnp.float64)
    assert float(ph.B_air) == pytest.approx(101325.0, rel=1e-12)
    assert float(ph.c0_air) == pytest.approx(np.sqrt(1.4 * 101325.0 / 1.29), rel=1e-12)
    # Tait with B = p_atm, gamma 1.4 is the isentropic ideal gas p_abs = p_atm (rho/rho0)^1.4
    rho = 1.1 * 1.29
    p_abs = 101325.0 + float(eos.tait_pressure(rho, 1.29, ph.B_air, 1.4))
    assert p_abs == pytest.approx(101325.0 * 1.1**1.4, rel=1e-12)
  with pytest.raises(ValueError, match="c_air_ratio"):
    make_physics(dim=2, dp=0.02, gravity=[0, -9.81], water_depth=0.6, two_phase=True,
                 c_air_rule="ideal_gas", c_air_ratio=8.0)
  with pytest.raises(ValueError, match="c_air_rule"):
    make_physics(dim=2, dp=0.02, gravity=[0, -9.81], water_depth=0.6, two_phase=True,
                 c_air_rule="stiff")
