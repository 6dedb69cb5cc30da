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


def test_a_fresh_list_rounded_to_its_row_multiple_is_not_refitted():
  """A search whose rows are a multiple of 8 wide (two-phase on the CPU): a fresh list of
  a scene whose fullest row is short (here 1.3 x it is less than the rounded width
  when the rounding is ignored) is kept, not reallocated at every output instant."""
  import os, sys
  sys.path.insert(0, os.path.dirname(__file__))
  from helpers import random_cloud
  st = random_cloud(n=200, seed=1, boundary=False, two_phase=False, speed=0.0)
  x = np.asarray(st.position)
  for h in (0.006, 0.008, 0.01, 0.012):
    search = neighbours.make_search(st.kind, x.min(0), x.max(0), h, 0.1 * h, fmt="dense",
                                    capacity_multiplier=1.0, method="sorted_cells",
                                    row_multiple=8)
    nbrs = search.allocate(st.position)
    fullest = int(np.max(np.sum(np.asarray(nbrs.idx) < st.n, axis=1)))
    if nbrs.idx.shape[1] > driver.REFIT_ROWS_ABOVE * fullest:
      break
  else:
    pytest.fail("no width at which the rounding alone exceeds the refit bound")
  assert nbrs.idx.shape[1] % 8 == 0 and search.row_multiple == 8
  runner = driver.Runner(None, search, None, 16)
  assert runner.fit_rows(st, nbrs) is nbrs and runner.stats.reallocations == 0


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
