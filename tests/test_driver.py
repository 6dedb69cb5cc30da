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
