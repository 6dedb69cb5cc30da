"""Dense neighbour rows from particles sorted by cell: the "sorted_cells" method.

A cell-linked list as DualSPHysics builds one: the particles are sorted by the index of
their cell (row-major, x fastest), so the cells cx - 1, cx, cx + 1 of one row of cells
are one contiguous range of sorted particles. A particle's candidates are then 3^(d-1)
ranges ("strips": one per neighbouring row of cells), each read as a run of at most S
sorted particles, where jax-md's cell list reads 3^d cells of its cell capacity.

What made jax-md's dense rebuild cost 3-5 right-hand sides (41 ms at 9,802 particles,
docs/performance.md "A rebuild at the price of a right-hand side") is how its rows are
compacted: a second gather and distance pass over every candidate, a cumulative sum
along the candidates (reduce-window on this backend: quadratic in the row's
candidates) and a scatter. Here one fused pass over the candidates packs which of them
are neighbours into 32-bit words (a sum of distinct bits), and each of the K output
slots finds its candidate by counting bits (population counts over the row's few words,
then a five-step search inside one word): no cumulative sum and no scatter over the
candidates, and the index gather only for the K kept slots. Same rows as jax-md's
(the same pairs; within a row in sorted-cell order).

The list is a jax-md ``partition.NeighborList`` (format Dense), so the rest of the
solver treats both methods alike: ``cell_list_capacity`` holds S, ``max_occupancy`` K,
``error`` jax-md's codes (CELL_LIST_OVERFLOW: a strip held more than S particles;
NEIGHBOR_LIST_OVERFLOW: a row more than K pairs). ``update`` rebuilds when some particle
has moved more than half the skin since the last build, jax-md's rule. The allocation
(outside jit, once a list) computes the same rows with NumPy on the host, slot by slot
those of the compiled rebuild: the compiled passes it used instead (fullest strip,
fullest row, rows) cost 2.9 s for the first list of the two-phase Zhou scene at dp 0.02,
nearly all of it compiling, against 0.3 s on the host.
"""
from __future__ import annotations

import functools
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

WORD = 32   # candidates per packed word (uint32)


def _take_in_rows(a, cols):
  """a[i, cols[i, j]] for [N, C] a and [N, K] cols: take_along_axis(a, cols, axis=1) as
  one gather from the flattened a (take_along_axis built [N, K, 2] index arrays: 8-11 %
  of a rebuild, docs/performance.md)."""
  rows = jnp.arange(a.shape[0], dtype=cols.dtype)[:, None] * a.shape[1]
  return a.reshape(-1)[rows + cols]


def moved_beyond_half_skin(position, reference, skin: float):
  """jax-md's rebuild test (jittable): has some particle moved more than half the skin
  from ``reference``? Leading batch axes are allowed (then: any member)."""
  moved = jnp.sum((position - reference) ** 2, axis=-1)
  return jnp.any(moved > (skin / 2.0) ** 2)


def make(box, cutoff: float, skin: float, boundary, capacity_multiplier: float, partition):
  """(allocate_fn, update_fn) of a dense list over positions in [0, box] (the search's
  padded box, a cell of room on every side); boundary [N] bool (boundary-boundary pairs
  are left out); cutoff: 2h; pairs are kept within cutoff + skin. ``partition`` is
  jax-md's module (for its NeighborList and error codes)."""
  box = np.asarray(box, float)
  dim = box.size
  reach = cutoff + skin
  ncell = np.maximum(np.floor(box / reach).astype(int), 3)
  cell = box / ncell                        # >= reach on every axis
  stride = np.concatenate([[1], np.cumprod(ncell[:-1])]).astype(np.int64)
  if int(np.prod(ncell)) >= 2**31:
    raise ValueError(f"{int(np.prod(ncell))} cells do not fit 32-bit cell indices: "
                     "a larger smoothing length or a smaller tank")
  # the strips: one per neighbouring row of cells (offsets -1, 0, 1 on axes 1..d-1),
  # each from cell cx - 1 to cx + 1 along x
  rows = np.array(list(itertools.product((-1, 0, 1), repeat=dim - 1)), np.int64)
  row_shift = (rows @ stride[1:] if dim > 1 else np.zeros(1, np.int64)) - 1
  n_strips = len(row_shift)
  boundary = jnp.asarray(boundary, bool)
  n = int(boundary.shape[0])
  reach2 = reach * reach
  PEC = partition.PartitionErrorCode

  def sorted_strips(xp, x):
    """order [N] (sorted position -> particle), lo, hi [N, strips] (ranges in sorted
    order) and each particle's own sorted position [N]; xp: jnp (the compiled rebuild)
    or np (the allocation, ``host_rows``)."""
    c = xp.floor(x / xp.asarray(cell, x.dtype)).astype(xp.int32)
    c = xp.clip(c, 1, xp.asarray(ncell - 2, xp.int32))
    key = xp.sum(c * xp.asarray(stride, xp.int32), axis=1)
    order = xp.argsort(key, stable=True).astype(xp.int32)
    start = xp.searchsorted(key[order], xp.arange(int(np.prod(ncell)) + 1, dtype=xp.int32),
                            side="left").astype(xp.int32)
    first = key[:, None] + xp.asarray(row_shift, xp.int32)[None, :]
    if xp is jnp:
      own = jnp.zeros((n,), jnp.int32).at[order].set(jnp.arange(n, dtype=jnp.int32))
    else:
      own = np.empty(n, np.int32)
      own[order] = np.arange(n, dtype=np.int32)
    return order, start[first], start[first + 3], own

  def candidates(xp, c, S, x, lo, hi, own, wall, x_all, wall_all, order):
    """The candidates c (ids: strip c // S, its (c % S)-th particle) of the rows whose
    positions x, strips lo, hi, own sorted positions and wall flags are given (x_all,
    wall_all: every particle's, order: the sort): their sorted positions and whether
    each is a neighbour (within 2h + skin, not itself, not wall-wall). xp: jnp (the
    compiled rebuild) or np (the allocation, ``host_rows``): one test for both."""
    strip, off = np.minimum(c // S, n_strips - 1), c % S
    real = xp.asarray(c < n_strips * S)
    pos = lo[:, strip] + xp.asarray(off, lo.dtype)
    ok = real & (pos < hi[:, strip])
    pos = xp.where(ok, pos, 0)
    xs = x_all[order]
    r2 = sum((x[:, i, None] - xs[pos, i]) ** 2 for i in range(dim))
    wall_sorted = wall_all[order]
    near = (ok & (r2 < reach2) & (pos != own[:, None])
            & ~(wall[:, None] & wall_sorted[pos]))
    return pos, near

  def words_of(x, order, lo, own, hi, S):
    """[N, W] uint32: bit b of word w says whether candidate 32 w + b (strip
    (32 w + b) // S, its (32 w + b) % S-th particle) is a neighbour."""
    W = math.ceil(n_strips * S / WORD)
    c = np.arange(W * WORD)
    _, near = candidates(jnp, c, S, x, lo, hi, own, boundary, x, boundary, order)
    bit = jnp.left_shift(jnp.uint32(1), jnp.asarray(c % WORD, jnp.uint32))
    packed = jnp.where(near, bit, jnp.uint32(0)).reshape(n, W, WORD)
    return jnp.sum(packed, axis=-1, dtype=jnp.uint32), W

  def rows_of(x, S, K):
    """idx [N, K] (padding N), the most particles of a strip, the most pairs of a row."""
    order, lo, hi, own = sorted_strips(jnp, x)
    words, W = words_of(x, order, lo, own, hi, S)
    pc = lax.population_count(words).astype(jnp.int32)
    incl = functools.reduce(lambda acc, w: acc + [acc[-1] + pc[:, w]], range(1, W),
                            [pc[:, 0]])
    incl = jnp.stack(incl, axis=1)                                  # [N, W]
    total = incl[:, -1]
    slot = jnp.arange(K, dtype=jnp.int32)[None, :]
    w = jnp.minimum(jnp.sum(incl[:, None, :] <= slot[:, :, None], axis=-1), W - 1)
    r = slot - _take_in_rows(incl - pc, w)                 # rank among the word's bits
    word = _take_in_rows(words, w)
    b = jnp.zeros_like(r)
    for width in (16, 8, 4, 2, 1):           # the r-th set bit of the word
      low = lax.population_count(jnp.right_shift(word, b.astype(jnp.uint32))
                                 & jnp.uint32((1 << width) - 1)).astype(jnp.int32)
      skip = r >= low
      r = jnp.where(skip, r - low, r)
      b = jnp.where(skip, b + width, b)
    cand = w * WORD + b
    strip = jnp.minimum(cand // S, n_strips - 1)
    pos = _take_in_rows(lo, strip) + cand % S
    kept = slot < total[:, None]
    idx = jnp.where(kept, order[jnp.where(kept, pos, 0)], n)
    return idx, jnp.max(hi - lo), jnp.max(total)

  rows_jit = jax.jit(rows_of, static_argnums=(1, 2))

  def listed(x, err, S, K):
    idx, most_in_strip, most_in_row = rows_jit(x, S, K)
    return _list(idx, x, err, most_in_strip > S, most_in_row > K, S, K)

  def _list(idx, x, err, strip_full, row_full, S, K):
    err = err.update(PEC.CELL_LIST_OVERFLOW, strip_full)
    err = err.update(PEC.NEIGHBOR_LIST_OVERFLOW, row_full)
    return partition.NeighborList(idx, x, err, S, K, partition.NeighborListFormat.Dense,
                                  float(np.min(cell)), None, update_fn)

  wall_host = np.asarray(boundary)

  def host_rows(x):
    """What the jitted rows compute, in NumPy on the host (the allocation: it runs once
    per list, where compiling the three jitted passes for each new particle count cost
    about a second): the fullest strip, and a function of the strip capacity S giving
    each row's pair count and its neighbours in the order ``rows_of`` lists them (the
    candidates' order: strip by strip, sorted position within a strip), by chunks of
    rows, each as wide as its fullest row (padding N)."""
    order, lo, hi, own = sorted_strips(np, x)

    def neighbours_of(S):
      step = max(1, (1 << 22) // (n_strips * S))      # about 4 M candidates at a time
      count, parts = np.zeros(n, np.int64), []
      for a in range(0, n, step):
        r = np.arange(a, min(a + step, n))
        pos, near = candidates(np, np.arange(n_strips * S), S, x[r], lo[r], hi[r],
                               own[r], wall_host[r], x, wall_host, order)
        count[r] = near.sum(1)
        m = int(count[r].max(initial=0))
        first = np.argsort(~near, axis=1, kind="stable")[:, :m]     # the first m neighbours
        parts.append((r, np.where(np.arange(m)[None, :] < count[r][:, None],
                                  order[np.take_along_axis(pos, first, 1)], n)))
      return count, parts

    return int(np.max(hi - lo)), neighbours_of

  def allocate_fn(position, extra_capacity: int = 0, strip_growth: float = 1.0):
    """A list sized for ``position``: strips of capacity_multiplier x strip_growth times
    the fullest strip, rows of capacity_multiplier times the fullest row plus
    extra_capacity (as jax-md sizes its cells and rows), built on the host
    (``host_rows``: the jitted rows, in NumPy). strip_growth > 1: the retry after an
    overflow (NeighbourSearch.allocate_grown), whose fresh strips, sized for the state
    the chunk starts from, may fill again within the chunk. Not jittable."""
    x = jnp.asarray(position)
    if x.shape != (n, dim):
      raise ValueError(f"positions of shape {tuple(x.shape)}, the search was made for "
                       f"({n}, {dim})")
    strip_most, neighbours_of = host_rows(np.asarray(x))
    S = max(int(math.ceil(strip_most * capacity_multiplier * strip_growth)), 1)
    count, parts = neighbours_of(S)
    most = int(count.max(initial=0))
    K = int(most * capacity_multiplier + extra_capacity)
    K = max(min(K, n - 1, n_strips * S), 1)
    idx = np.full((n, K), n, np.int32)
    for r, part in parts:
      idx[r, :part.shape[1]] = part[:, :K]
    err = partition.PartitionError(jnp.zeros((), jnp.uint8))
    return _list(jnp.asarray(idx), x, err, jnp.asarray(strip_most > S),
                 jnp.asarray(most > K), S, K)

  def update_fn(position, nbrs):
    """``nbrs`` if no particle has moved more than half the skin since it was built,
    else a list rebuilt for ``position`` with its capacities (jittable)."""
    S, K = nbrs.cell_list_capacity, nbrs.max_occupancy
    return lax.cond(moved_beyond_half_skin(position, nbrs.reference_position, skin),
                    lambda: listed(position, nbrs.error, S, K),
                    lambda: nbrs)

  return allocate_fn, update_fn
