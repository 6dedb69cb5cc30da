import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import pytest

from sph2p_jax.numerics import neighbours
from sph2p_jax.physics.state import BOUNDARY, FLUID

from helpers import random_cloud


def _search(state, h, skin, **kw):
  x = np.asarray(state.position)
  return neighbours.make_search(state.kind, x.min(0), x.max(0), h, skin, **kw)


METHOD_FORMATS = [("cell_list", "ordered_sparse"), ("all_pairs", "ordered_sparse"),
                  ("sorted_cells", "dense")]


@pytest.mark.parametrize("method,fmt", METHOD_FORMATS)
@pytest.mark.parametrize("seed", [0, 1])
def test_pairs_equal_brute_force_random(method, fmt, seed):
  st = random_cloud(n=400, seed=seed)
  h = 0.03
  s = _search(st, h, 0.2 * h, method=method, fmt=fmt)
  nbrs = s.allocate(st.position)
  assert not neighbours.overflowed(nbrs)
  got = neighbours.pair_set(nbrs, st.position, 2 * h)
  want = neighbours.brute_force_pairs(st.position, st.kind, 2 * h)
  assert got == want and len(want) > 1000


@pytest.mark.parametrize("dim", [2, 3])
def test_sorted_cells_rows_are_jax_mds_rows(dim):
  """Row by row, the sorted-cell list holds the pairs of jax-md's dense cell list (each
  within 2h + skin, boundary-boundary and self left out), at the same row width, in 2-D
  and 3-D; and after the particles move, its rebuild again equals jax-md's. The
  allocation builds its rows on the host (NumPy), the rebuild compiled: the same rows,
  slot by slot, at the same positions."""
  import jax
  st = random_cloud(n=700 if dim == 2 else 512, dim=dim, seed=3)
  h = 0.03
  ours = _search(st, h, 0.2 * h, method="sorted_cells", fmt="dense")
  theirs = _search(st, h, 0.2 * h, method="cell_list", fmt="dense")
  rows = lambda nb: [set(r[r < st.n].tolist()) for r in np.asarray(nb.idx)]
  a, b = ours.allocate(st.position), theirs.allocate(st.position)
  assert a.idx.shape == b.idx.shape and rows(a) == rows(b)
  assert sum(map(len, rows(a))) > 20 * st.n
  if dim == 3:            # the rebuild below is the same code in 3-D (compiles are slow)
    return
  rebuild = jax.jit(ours.rebuild)
  np.testing.assert_array_equal(np.asarray(rebuild(st.position, a).idx), np.asarray(a.idx))
  moved = st.position + jnp.asarray(np.random.default_rng(0).uniform(-0.3, 0.3, st.position.shape)) * h
  a2, b2 = rebuild(moved, a), jax.jit(theirs.rebuild)(moved, b)
  assert neighbours.overflowed(a2) == neighbours.overflowed(b2)
  if not neighbours.overflowed(a2):
    assert rows(a2) == rows(b2)
  a3, b3 = ours.allocate(moved), theirs.allocate(moved)
  assert rows(a3) == rows(b3)


def test_sorted_cells_flag_a_full_strip_and_a_full_row():
  """The sorted-cell list reports an overflow (did_buffer_overflow, jax-md's codes) when
  a strip of cells holds more particles than its capacity or a row more pairs than its
  width, and a fresh allocation for the moved particles holds every pair again."""
  import jax
  partition, _ = neighbours._jax_md()      # not `import jax_md`: its __init__ takes ~10 s
  st = random_cloud(n=300, seed=2, boundary=False)
  h = 0.03
  s = _search(st, h, 0.2 * h, method="sorted_cells", fmt="dense", capacity_multiplier=1.0)
  nbrs = s.allocate(st.position)
  assert not neighbours.overflowed(nbrs)
  centre = jnp.mean(st.position, axis=0)
  squeezed = centre + 0.7 * (st.position - centre)
  update = jax.jit(s.update)
  nb = update(squeezed, nbrs)
  code = int(nb.error.code)
  assert code & int(partition.PartitionErrorCode.CELL_LIST_OVERFLOW)
  assert code & int(partition.PartitionErrorCode.NEIGHBOR_LIST_OVERFLOW)
  wide = dataclasses.replace(nbrs, cell_list_capacity=4 * nbrs.cell_list_capacity)
  nb = update(squeezed, wide)            # room in the strips, not in the rows
  assert int(nb.error.code) == int(partition.PartitionErrorCode.NEIGHBOR_LIST_OVERFLOW)
  again = s.allocate(squeezed)
  assert not neighbours.overflowed(again)
  assert neighbours.pair_set(again, squeezed, 2 * h) == neighbours.brute_force_pairs(
      squeezed, st.kind, 2 * h)


def test_sorted_cells_are_dense_only_and_say_so():
  st = random_cloud(n=400, boundary=False)
  with pytest.raises(ValueError, match="sorted_cells builds dense lists only.*cell_list"):
    _search(st, 0.03, 0.01, method="sorted_cells", fmt="ordered_sparse")
  with pytest.raises(ValueError, match="neighbour method must be one of"):
    _search(st, 0.03, 0.01, method="octree")


def test_pairs_lattice_near_walls_and_no_boundary_pairs():
  from sph2p_jax.io import config, scene
  cfg = config.validate({"scene": {"dp": 0.02, "tank": [0.3, 0.2], "air": True,
                                    "water": [{"origin": [0, 0], "size": [0.1, 0.1]}]},
                         "time": {"t_end": 0.1}})
  sc = scene.build(cfg)
  h = sc.physics.h
  s = neighbours.make_search(sc.state.kind, sc.lo, sc.hi, h, 0.3 * h, method="cell_list")
  nbrs = s.allocate(sc.state.position)
  got = neighbours.pair_set(nbrs, sc.state.position, 2 * h)
  want = neighbours.brute_force_pairs(sc.state.position, sc.state.kind, 2 * h)
  assert got == want
  kind = np.asarray(sc.state.kind)
  assert not any(kind[i] == BOUNDARY and kind[j] == BOUNDARY for i, j in got)
  assert any(kind[i] != kind[j] for i, j in got)  # fluid-wall pairs are there


@pytest.mark.parametrize("method,fmt", [METHOD_FORMATS[0], METHOD_FORMATS[2]])
def test_update_keeps_pairs_within_skin_and_rebuilds_after(method, fmt):
  st = random_cloud(n=300, seed=3, boundary=False)
  h = 0.03
  s = _search(st, h, 0.3 * h, method=method, fmt=fmt)
  nbrs = s.allocate(st.position)
  moved = st.position + 0.1 * h  # uniform shift below skin/2: no rebuild needed
  nb2 = s.update(moved, nbrs)
  assert neighbours.pair_set(nb2, moved, 2 * h) == neighbours.brute_force_pairs(moved, st.kind, 2 * h)
  rng = np.random.default_rng(1)
  far = st.position + jnp.asarray(rng.uniform(-0.4, 0.4, st.position.shape)) * h
  nb3 = s.update(far, nbrs)
  assert neighbours.pair_set(nb3, far, 2 * h) == neighbours.brute_force_pairs(far, st.kind, 2 * h)


@pytest.mark.parametrize("method,fmt", [METHOD_FORMATS[0], METHOD_FORMATS[2]])
def test_rebuild_decision_and_forced_rebuild_as_jax_md_takes_them(method, fmt):
  """needs_rebuild is jax-md's skin test (a particle moved beyond half the skin), for one
  run or a batch; rebuild rebuilds whatever moved (and then holds the exact pairs); the
  sorted-cell list's update takes the same decision."""
  import jax
  st = random_cloud(n=300, seed=5, boundary=False)
  h, skin = 0.03, 0.3 * 0.03
  s = _search(st, h, skin, method=method, fmt=fmt)
  nbrs = s.allocate(st.position)
  one = jnp.zeros_like(st.position).at[7, 0].set(1.0)
  assert not bool(s.needs_rebuild(st.position, nbrs))
  assert not bool(s.needs_rebuild(st.position + 0.45 * skin * one, nbrs))
  assert bool(s.needs_rebuild(st.position + 0.55 * skin * one, nbrs))
  # jax-md's update agrees: it moves the reference positions only when the test is true
  for f, rebuilt in ((0.45, False), (0.55, True)):
    nb = s.update(st.position + f * skin * one, nbrs)
    assert (not np.array_equal(np.asarray(nb.reference_position),
                               np.asarray(nbrs.reference_position))) == rebuilt
  # a batch of two: one member that moved decides for both
  batch = jnp.stack([st.position, st.position + 0.55 * skin * one])
  nbrs2 = jax.tree.map(lambda x: jnp.stack([x, x]), nbrs)
  assert bool(s.needs_rebuild(batch, nbrs2))
  assert not bool(s.needs_rebuild(batch[:1], jax.tree.map(lambda x: x[:1], nbrs2)))
  # a forced rebuild after a small move: new reference positions, the exact pairs
  small = st.position + 0.2 * skin * one
  nb = jax.jit(s.rebuild)(small, nbrs)
  np.testing.assert_allclose(np.asarray(nb.reference_position),
                             np.asarray(small - jnp.asarray(s.origin, small.dtype)), atol=1e-6)
  assert neighbours.pair_set(nb, small, 2 * h) == neighbours.brute_force_pairs(
      small, st.kind, 2 * h)


def test_restore_gives_the_saved_list_back_and_refuses_another_search():
  st = random_cloud(n=200, seed=6)
  h = 0.03
  s = _search(st, h, 0.3 * h, fmt="dense")
  nbrs = s.allocate(st.position, extra_capacity=2)
  saved = neighbours.saved(nbrs, s)
  assert saved["format"] == "dense" and saved["method"] == s.method
  back = s.restore(saved)
  np.testing.assert_array_equal(np.asarray(back.idx), np.asarray(nbrs.idx))
  assert back.max_occupancy == nbrs.max_occupancy
  other = _search(st, h, 0.3 * h, fmt="ordered_sparse")
  with pytest.raises(ValueError, match="saved neighbour list is dense, the search builds "
                                       "ordered_sparse"):
    other.restore(saved)
  wide = neighbours.make_search(st.kind, np.asarray(st.position).min(0),
                                np.asarray(st.position).max(0), h, 0.3 * h, fmt="dense",
                                method="all_pairs")
  with pytest.raises(ValueError, match="built by the method sorted_cells, the search "
                                       "uses all_pairs.*neighbour_method"):
    wide.restore(saved)
  jax_md_cells = neighbours.make_search(st.kind, np.asarray(st.position).min(0),
                                        np.asarray(st.position).max(0), h, 0.3 * h,
                                        fmt="dense", method="cell_list")
  theirs = neighbours.saved(jax_md_cells.allocate(st.position), jax_md_cells)
  np.testing.assert_array_equal(np.asarray(jax_md_cells.restore(theirs).idx), theirs["idx"])
  with pytest.raises(ValueError, match="use of a cell list"):
    wide.restore(dict(theirs, method=""))


def test_overflow_detected_and_recovered():
  """A list sized for a sparse cloud overflows when the cloud is compressed; the driver's
  reallocation gives the same pairs as a generous capacity."""
  st = random_cloud(n=400, seed=2, boundary=False)
  h = 0.03
  s = _search(st, h, 0.2 * h, capacity_multiplier=1.0)
  nbrs = s.allocate(st.position)
  centre = jnp.mean(st.position, axis=0)
  squeezed = centre + 0.8 * (st.position - centre)
  nb = s.update(squeezed, nbrs)
  assert neighbours.overflowed(nb)
  again = s.allocate(squeezed)
  assert not neighbours.overflowed(again)
  generous = _search(st, h, 0.2 * h, capacity_multiplier=3.0).allocate(squeezed)
  assert (neighbours.pair_set(again, squeezed, 2 * h)
          == neighbours.pair_set(generous, squeezed, 2 * h)
          == neighbours.brute_force_pairs(squeezed, st.kind, 2 * h))


@pytest.mark.parametrize("fmt", ["dense", "ordered_sparse", "sparse"])
def test_a_grown_list_has_the_room_it_asks_for(fmt):
  """allocate_grown(x, g): dense rows, or the sparse pair buffer, g times a plain
  allocation's (jax-md's extra_capacity is per particle: per row dense, x N sparse), the
  same pairs; g <= 1 is the plain allocation."""
  st = random_cloud(n=400, seed=5, boundary=False)
  s = _search(st, 0.03, 0.006, fmt=fmt)
  plain = s.allocate(st.position)
  assert s.allocate_grown(st.position, 1.0).idx.shape == plain.idx.shape
  for g in (1.5, 2.25):
    grown = s.allocate_grown(st.position, g)
    w0, w = plain.idx.shape[-1], grown.idx.shape[-1]
    assert g * w0 <= w <= g * w0 + st.n, (fmt, g, w0, w)
    assert grown.idx.shape[:-1] == plain.idx.shape[:-1]
    assert neighbours.pair_set(grown, st.position, 0.06) == neighbours.pair_set(
        plain, st.position, 0.06)


@pytest.mark.parametrize("fmt", ["dense", "ordered_sparse", "sparse"])
def test_a_rollout_list_has_room_by_the_mean_pairs(fmt):
  """allocate_for_rollout(x, c): each particle ceil((c - 1) x mean stored pairs) + 1 more
  room than a plain allocation (per dense row; x N in a sparse buffer), the same pairs."""
  st = random_cloud(n=400, seed=5, boundary=False)
  s = _search(st, 0.03, 0.006, fmt=fmt)
  plain = s.allocate(st.position)
  mean = neighbours.pair_count(plain) / st.n
  for c in (1.0, 1.5, 2.25):
    roomy = s.allocate_for_rollout(st.position, c)
    extra = int(np.ceil((c - 1.0) * mean)) + 1
    w0, w = plain.idx.shape[-1], roomy.idx.shape[-1]
    assert w == w0 + (extra if fmt == "dense" else extra * st.n), (fmt, c, w0, w)
    assert neighbours.pair_set(roomy, st.position, 0.06) == neighbours.pair_set(
        plain, st.position, 0.06)


@pytest.mark.parametrize("fmt, n, method", [("ordered_sparse", 200, "cell_list"),
                                             ("dense", 400, "sorted_cells")])
def test_driver_recovers_from_overflow_mid_run(fmt, n, method):
  """simulate() reallocates and redoes the chunk: same result as a generous list.

  With sorted_cells the converging cloud fills its fullest strip past
  capacity_multiplier within one chunk, from whatever state the chunk starts: the retry
  must grow the strips (S), not only the rows, or every retry overflows again
  (NeighbourOverflow after 8 retries: the peers' dam break at h = 1.3 dp did,
  2026-12-20)."""
  from sph2p_jax.numerics import driver, health
  from helpers import physics_for
  st = random_cloud(n=n, seed=4, boundary=False, two_phase=False, speed=0.0)
  ph = physics_for(st, gravity=[0.0, 0.0])
  centre = np.asarray(st.position).mean(0)
  st = st.replace(velocity=-3.0 * (st.position - centre), velocity_prev=-3.0 * (st.position - centre))
  lim = health.Limits(lo=(-1.0, -1.0), hi=(1.0, 1.0), water_band=(0.1, 10.0))
  out = []
  for mult in (1.0, 4.0):
    s = _search(st, ph.h, 0.1 * ph.h, fmt=fmt, capacity_multiplier=mult)
    assert s.method == method
    sol = driver.simulate(st, ph, 0.02, search=s, limits=lim, every=0.01, chunk=16)
    out.append((sol.state, sol.stats.reallocations, sol.stats.reallocation_s))
  assert out[0][1] >= 1 and out[1][1] == 0
  # the overflowed chunks and their reallocations are timed apart from the steps kept
  assert out[0][2] > 0.0 and out[1][2] == 0.0
  np.testing.assert_allclose(np.asarray(out[0][0].position), np.asarray(out[1][0].position),
                             rtol=1e-9, atol=1e-12)


def test_rows_a_multiple_wide_hold_the_same_pairs_and_rebuild_alike():
  """row_multiple rounds a sorted_cells row width up to its multiple (room the grouped
  pair loop pads to anyway); the rows hold the same neighbours in the same order, and
  the compiled rebuild fills the wider rows as the allocation does."""
  st = random_cloud(n=400, seed=4, boundary=True)
  plain = _search(st, 0.03, 0.01, fmt="dense", capacity_multiplier=1.0)
  wide = _search(st, 0.03, 0.01, fmt="dense", capacity_multiplier=1.0, row_multiple=8)
  a, b = plain.allocate(st.position), wide.allocate(st.position)
  k = a.idx.shape[1]
  assert k % 8 != 0, "the cloud's width must not be a multiple already"
  assert b.idx.shape[1] == -(-k // 8) * 8 and b.max_occupancy == b.idx.shape[1]
  np.testing.assert_array_equal(np.asarray(b.idx[:, :k]), np.asarray(a.idx))
  assert np.all(np.asarray(b.idx[:, k:]) == st.n)
  rebuilt = wide.rebuild(st.position, b)
  np.testing.assert_array_equal(np.asarray(rebuilt.idx), np.asarray(b.idx))


def test_the_scene_search_rounds_rows_only_where_the_loop_groups_them():
  from sph2p_jax import api
  from sph2p_jax.io import config
  from sph2p_jax.numerics import reductions
  from helpers import tiny_dam_break
  for air in (True, False):
    sc = api.build(config.validate(tiny_dam_break(0.02, probes={}, scene={"air": air})))
    k = api.make_search(sc).allocate(sc.state.position).idx.shape[1]
    lanes = reductions.row_groups(air)
    assert (k % lanes == 0) if lanes else True
    assert lanes == (8 if air else None)


def test_a_grown_sorted_cells_list_has_wider_strips_and_rows():
  st = random_cloud(n=400, seed=0, boundary=False)
  s = _search(st, 0.03, 0.01, fmt="dense")
  plain, grown = s.allocate(st.position), s.allocate_grown(st.position, 2.25)
  # plain: S = ceil(1.1 x the fullest strip); grown: ceil(1.1 x 2.25 x the fullest strip)
  assert 2.25 * plain.cell_list_capacity - 2.25 <= grown.cell_list_capacity <= math.ceil(
      2.25 * plain.cell_list_capacity)
  assert grown.max_occupancy > 2 * plain.max_occupancy


def test_all_pairs_only_for_tiny_scenes():
  st = random_cloud(n=50, boundary=False)
  assert _search(st, 0.03, 0.01).method == "all_pairs"
  big = random_cloud(n=400, boundary=False)
  assert _search(big, 0.03, 0.01).method == "cell_list"
  assert _search(big, 0.03, 0.01, fmt="dense").method == "sorted_cells"
  with pytest.raises(ValueError, match="format"):
    _search(big, 0.03, 0.01, fmt="csr")


def test_jax_md_loads_only_what_the_search_needs_and_stays_importable():
  """make_search imports jax_md.partition and space without the package __init__ (which
  imports every submodule: ~10 s); a later `import jax_md` is still the whole package."""
  import subprocess
  import sys
  from pathlib import Path
  code = (
      "import sys, numpy as np\n"
      "from sph2p_jax.numerics import neighbours\n"
      "s = neighbours.make_search(np.zeros(200, np.int8), [0, 0], [1, 1], 0.05, 0.01)\n"
      "nb = s.allocate(np.random.default_rng(0).random((200, 2)))\n"
      "loaded = sorted(k for k in sys.modules if k.startswith('jax_md'))\n"
      "print(loaded)\n"
      "assert 'jax_md' not in sys.modules and 'jax_md.energy' not in sys.modules, loaded\n"
      "import jax_md\n"
      "assert jax_md.partition is neighbours._jax_md()[0] and hasattr(jax_md, 'energy')\n"
      "print('ok')\n")
  root = str(Path(__file__).parents[1])
  out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=300, cwd=root,
                       env={**__import__("os").environ, "PYTHONPATH": root})
  assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-2000:]
