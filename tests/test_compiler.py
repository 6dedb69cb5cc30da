"""numerics/compiler.py: the fast-math compiler options, what they keep (NaN, inf, exact
division) and that the solver's programs compile with them."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sph2p_jax import api
from sph2p_jax.io import output
from sph2p_jax.numerics import compiler, driver, health, integrator

from helpers import tiny_dam_break


def test_options_on_the_cpu_are_fast_math_with_nans_infs_division_and_functions_honoured(
    monkeypatch):
  monkeypatch.delenv(compiler.ENV, raising=False)
  opts = compiler.options("cpu")
  assert opts["xla_cpu_enable_fast_math"] is True
  for honoured in ("nans", "infs", "division", "functions"):
    assert opts[f"xla_cpu_fast_math_honor_{honoured}"] is True
  assert compiler.options("gpu") == {}       # other backends keep their compiler's defaults


@pytest.mark.parametrize("value, fast", [("0", False), ("off", False), ("1", True),
                                         ("Yes", True)])
def test_the_environment_variable_turns_fast_math_off_and_on(monkeypatch, value, fast):
  monkeypatch.setenv(compiler.ENV, value)
  assert bool(compiler.options("cpu")) is fast


def test_a_bad_environment_value_says_what_to_set(monkeypatch):
  monkeypatch.setenv(compiler.ENV, "fast")
  with pytest.raises(ValueError, match="SPH2P_JAX_FAST_MATH='fast'.*set it to 1"):
    compiler.options("cpu")


def test_nan_and_inf_are_still_seen_and_division_is_unchanged_under_the_options():
  """What health.py's checks need: isnan, isfinite and max see a NaN or inf in a
  reduction that fast math may reassociate; a division and a power give the same bits
  as in the program compiled without the options (no reciprocal or pow approximation)."""
  def f(x):
    return jnp.isnan(x).any(), jnp.isfinite(x).all(), jnp.max(x), jnp.sum(x), x / 3.0

  for bad in (jnp.nan, jnp.inf):
    x = jnp.tile(jnp.array([1.0, 2.0, bad, 4.0], jnp.float32), 300)
    any_nan, all_finite, mx, total, third = compiler.jit(f)(x)
    assert bool(any_nan) is bool(np.isnan(bad))
    assert not bool(all_finite)
    assert np.isnan(float(mx)) if np.isnan(bad) else float(mx) == np.inf
    assert not np.isfinite(float(total))
  y = jnp.linspace(1.0, 2.0, 1001, dtype=jnp.float32)
  g = lambda v, d: (v / d, (v / 1.5) ** 7.0, jnp.sqrt(v))
  for fast, plain in zip(compiler.jit(g)(y, 3.0), jax.jit(g)(y, 3.0)):
    np.testing.assert_array_equal(np.asarray(fast), np.asarray(plain))


def _tiny_scene():
  sc = api.build(tiny_dam_break(0.1))
  search = api.make_search(sc)
  return sc, search


def test_the_runner_compiles_its_chunk_with_the_options(monkeypatch):
  """The runner's chunk is made by compiler.jit (its lower().compile() keeps the options)."""
  sc, search = _tiny_scene()
  seen = []
  real = compiler.jit
  monkeypatch.setattr(compiler, "jit", lambda fun, **kw: seen.append(fun) or real(fun, **kw))
  r = driver.Runner(sc.physics, search, sc.limits, 8)
  nb = r.allocate(sc.state)
  r.compiled(sc.state, nb, health.initial(1.0, sc.state.density.dtype))
  assert [f.__name__ for f in seen] == ["chunk"]


def test_a_fast_math_chunk_matches_the_ieee_ordered_one_to_float32_round_off(monkeypatch):
  """64 steps of the tiny two-phase dam break: the same state to round-off of sums taken
  in another order (positions to 1e-6 m, densities to 1e-5 of rho0)."""
  sc, search = _tiny_scene()
  nb = search.allocate(sc.state.position)
  hl = health.initial(1.0, sc.state.density.dtype)
  out = {}
  for fast in ("1", "0"):
    monkeypatch.setenv(compiler.ENV, fast)
    chunk = integrator.make_chunk(search, 64, sc.limits)
    st, _, h = chunk.lower(sc.state, nb, hl, sc.physics).compile()(
        sc.state, nb, hl, sc.physics)
    assert int(h.cause) == 0
    out[fast] = st
  a, b = out["1"], out["0"]
  assert float(a.time) > 0.0 and float(a.time) == pytest.approx(float(b.time), rel=1e-5)
  np.testing.assert_allclose(np.asarray(a.position), np.asarray(b.position), atol=1e-6)
  np.testing.assert_allclose(np.asarray(a.density), np.asarray(b.density),
                             rtol=1e-5)


def test_provenance_records_the_compiler_options(monkeypatch):
  monkeypatch.setenv(compiler.ENV, "1")
  assert output.provenance()["compiler_options"] == compiler.options()
  monkeypatch.setenv(compiler.ENV, "0")
  assert output.provenance()["compiler_options"] == {}
