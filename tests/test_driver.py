"""driver.py: the retry loop, bounded, and the output instants."""
import numpy as np
import pytest

from sph2p_jax.numerics import driver, neighbours


def test_retry_redoes_until_the_result_stands_and_is_bounded():
  calls = []

  def attempt(i):
    calls.append(i)
    return (None, "too small") if i < 3 else (f"done at {i}", None)

  assert driver.retry(attempt) == "done at 3" and calls == [0, 1, 2, 3]
  calls.clear()

  def never(i):
    calls.append(i)
    return None, "too small"

  with pytest.raises(neighbours.NeighbourOverflow, match="too small still after 4 retries"):
    driver.retry(never, limit=4, error=neighbours.NeighbourOverflow)
  assert calls == [0, 1, 2, 3, 4]                # limit + 1 tries, no more


def test_output_times_include_t_end_and_skip_the_start():
  np.testing.assert_allclose(driver.output_times(0.0, 0.05, 0.02), [0.02, 0.04, 0.05])
  np.testing.assert_allclose(driver.output_times(0.0199999, 0.06, 0.02), [0.04, 0.06])


def test_rows_wider_than_the_flow_needs_are_refitted():
  """A dense list whose rows are over REFIT_ROWS_ABOVE times a fresh list's (as an
  overflow in a compressed moment leaves them) is allocated afresh at the next output
  instant, and counted; a list of the right width is kept as it is."""
  import sys, os
  sys.path.insert(0, os.path.dirname(__file__))
  from helpers import tiny_dam_break
  from sph2p_jax import api
  from sph2p_jax.io import config
  sc = api.build(config.validate(tiny_dam_break(0.01, probes={})))
  search = api.make_search(sc)
  runner = driver.Runner(sc.physics, search, sc.limits, 16)
  fresh = runner.allocate(sc.state)
  wide = runner.allocate(sc.state, extra=2.0)
  k_fresh, k_wide = fresh.idx.shape[1], wide.idx.shape[1]
  assert k_wide > driver.REFIT_ROWS_ABOVE * k_fresh
  assert runner.fit_rows(sc.state, fresh) is fresh
  assert runner.fit_rows(sc.state, wide).idx.shape[1] == k_fresh
  assert runner.stats.reallocations == 1 and runner.stats.reallocation_s > 0.0
  # through a run that starts on the wide list: after its first output instant the
  # run goes on with rows of a fresh list's width
  sol = api.simulate(sc, 0.01, every=0.005, runner=driver.Runner(sc.physics, search,
                                                                  sc.limits, 16))
  runner2 = driver.Runner(sc.physics, search, sc.limits, 16)
  sol2 = driver.simulate(sc.state, sc.physics, 0.01, search=search, limits=sc.limits,
                         every=0.005, runner=runner2, nbrs=runner2.allocate(sc.state, 2.0))
  assert runner2.stats.reallocations == 1 and runner2.nbrs.idx.shape[1] <= k_fresh + 2
  assert int(sol2.health.cause) == 0 and len(sol2.times) == len(sol.times) == 2
  np.testing.assert_allclose(np.asarray(sol2.state.position), np.asarray(sol.state.position),
                             atol=1e-6)
