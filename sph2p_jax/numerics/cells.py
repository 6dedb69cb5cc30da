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

The compiled rebuild tests the candidates by blocks: the sorted particles of one cell,
LANES at a time (a cell of m particles holds ceil(m / LANES) blocks), share their
strips, so each strip's particles are gathered once a block, not once a particle, and
the distance test of a block's lanes against its candidates is one broadcast pass that
XLA vectorises over the lanes (on the CPU: 8 float32 lanes of one AVX2 register), with
no gather inside it; the slot search runs per lane with selects over the few words
instead of gathers. Measured at 22,760 particles (the soft-air Zhou scene at dp 0.01):
docs/performance.md, "The rebuild by blocks of a cell".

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
LANES = 8   # sorted particles of one cell tested together (a block)
FLUID_CODE, WALL_CODE, GHOST_CODE = 0, 1, 2   # what a point is to the search


def listed_codes(mine, theirs):
  """Whether a row of code ``mine`` lists a candidate of code ``theirs`` (any array
  type; codes as ints or floats): a fluid row lists fluid and walls, a wall row and a
  ghost row (mDBC's ghost nodes: points that only query) list fluid; no row lists a
  ghost. With codes 0 and 1 only: every pair but wall-wall."""
  return (theirs < 0.5) | ((theirs < 1.5) & (mine < 0.5))


def moved_beyond_half_skin(position, reference, skin: float):
  """jax-md's rebuild test (jittable): has some particle moved more than half the skin
  from ``reference``? Leading batch axes are allowed (then: any member)."""
  moved = jnp.sum((position - reference) ** 2, axis=-1)
  return jnp.any(moved > (skin / 2.0) ** 2)


def make(box, cutoff: float, skin: float, boundary, capacity_multiplier: float, partition,
         row_multiple: int = 1):
  """(allocate_fn, update_fn) of a dense list over positions in [0, box] (the search's
  padded box, a cell of room on every side); boundary [N] bool (boundary-boundary pairs
  are left out), or [N] int codes (``FLUID_CODE``, ``WALL_CODE``, ``GHOST_CODE``: points
  that only query, as mDBC's ghost nodes, walls.py; who lists whom: ``listed_codes``;
  ghosts sort after every particle, so no strip holds one); cutoff: 2h; pairs are kept
  within cutoff + skin. ``partition`` is
  jax-md's module (for its NeighborList and error codes). row_multiple: rows are
  allocated a multiple of this many slots wide (the pair loop's group,
  reductions.ROW_LANES, where it reads rows in groups: the slots up to the next multiple
  cost the loop nothing, and as room they spare reallocations)."""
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
  code = np.asarray(boundary).astype(np.int32)      # bool flags: 0 fluid, 1 wall
  n = int(code.shape[0])
  reach2 = reach * reach
  PEC = partition.PartitionErrorCode

  n_cells = int(np.prod(ncell))
  # ghost points (they only query) sort after every particle, each by its cell, so the
  # strips the rows read hold particles alone: a ghost's key is its cell + n_cells
  ghost = code == GHOST_CODE
  n_keys = n_cells * (2 if ghost.any() else 1)
  ghost_offset = ghost.astype(np.int32) * np.int32(n_cells)

  def cell_key(xp, x):
    """[N] int32: each particle's cell index (row-major, x fastest; clipped to the usable
    cells), one definition for the allocation (xp = np) and the compiled rebuild (jnp),
    divided in x's own precision so both put a particle on a cell face alike."""
    c = xp.clip(xp.floor(x / xp.asarray(cell, x.dtype)).astype(xp.int32), 1,
                xp.asarray(ncell - 2, xp.int32))
    return xp.sum(c * xp.asarray(stride, xp.int32), axis=1, dtype=xp.int32)

  def sort_key(xp, x):
    """[N] int32: the cell index, plus n_cells for a ghost point (``cell_key``)."""
    return cell_key(xp, x) + xp.asarray(ghost_offset)

  def sorted_strips(x):
    """order [N] (sorted position -> particle), lo, hi [N, strips] (ranges in sorted
    order) and each particle's own sorted position [N], on the host (the allocation)."""
    key = sort_key(np, x)
    order = np.argsort(key, kind="stable").astype(np.int32)
    start = np.searchsorted(key[order], np.arange(n_keys + 1), side="left")
    first = (key % n_cells)[:, None] + row_shift[None, :]      # the particles' strips
    own = np.empty(n, np.int32)
    own[order] = np.arange(n, dtype=np.int32)
    return order, start[first].astype(np.int32), start[first + 3].astype(np.int32), own

  def candidates(c, S, x, lo, hi, own, wall, x_all, wall_all, order):
    """The candidates c (ids: strip c // S, its (c % S)-th particle) of the rows whose
    positions x, strips lo, hi, own sorted positions and codes are given (x_all,
    wall_all: every particle's, order: the sort), on the host: their sorted positions
    and whether each is a neighbour (within 2h + skin, not itself, ``listed_codes``), the
    test ``rows_of`` makes compiled."""
    strip, off = np.minimum(c // S, n_strips - 1), c % S
    pos = lo[:, strip] + off
    ok = (c < n_strips * S) & (pos < hi[:, strip])
    pos = np.where(ok, pos, 0)
    xs = x_all[order]
    r2 = sum((x[:, i, None] - xs[pos, i]) ** 2 for i in range(dim))
    near = (ok & (r2 < reach2) & (pos != own[:, None])
            & listed_codes(wall[:, None], wall_all[order][pos]))
    return pos, near

  # --- the compiled rebuild: blocks of LANES sorted particles of one cell share their
  # strips, so a strip's particles are read once a block (one gather of [blocks, strips x
  # S] rows) and tested against the block's lanes in one vectorised pass -------------
  n_usable = int(np.prod(ncell - 2))         # the cells a particle can be in (clipped)
  # a cell of m particles holds ceil(m / LANES) blocks: at most n / LANES + (LANES - 1)
  # / LANES per occupied cell, so this many blocks never overflow
  n_blocks = int(math.ceil((n + (LANES - 1) * min(n_usable * (n_keys // n_cells), n))
                           / LANES))
  key_bits = n_keys.bit_length()             # bits of a key, 0 .. n_keys - 1
  id_bits = max((n - 1).bit_length(), 1)      # bits of a particle id, 0 .. n - 1

  def by_strip(v, s):
    """v[block, s] for v [blocks, strips] and strip indices s [blocks or 1, ...], by
    selects (a gather of the strips' starts here cost a transpose in the fused loop)."""
    column = lambda k: v[:, k].reshape((-1,) + (1,) * (s.ndim - 1))
    return functools.reduce(lambda acc, k: jnp.where(s == k, column(k), acc),
                            range(1, n_strips), column(0))

  def sort_by_cell(key):
    """order [N] (sorted position -> particle): by cell, then by particle id (a stable
    sort). One sort of the packed key * 2^id_bits + id where it fits in 31 bits (XLA's
    CPU sort of one operand: 0.7 against 3.6 ms for argsort's two at 22,760 particles),
    argsort otherwise."""
    ids = jnp.arange(n, dtype=jnp.int32)
    if key_bits + id_bits <= 31:
      return jnp.sort(key * (1 << id_bits) + ids) & ((1 << id_bits) - 1)
    return jnp.argsort(key, stable=True).astype(jnp.int32)

  def rows_of(x, S, K):
    """idx [N, K] (padding N), the most particles of a strip, the most pairs of a row."""
    key = sort_key(jnp, x)
    order = sort_by_cell(key)
    start = jnp.searchsorted(key[order], jnp.arange(n_keys + 1, dtype=jnp.int32),
                             side="left").astype(jnp.int32)
    # the blocks: cell by cell, ceil(m / LANES) of them for a cell of m particles
    per_cell = (start[1:] - start[:-1] + (LANES - 1)) // LANES
    blocks_to = jnp.cumsum(per_cell, dtype=jnp.int32)
    b = jnp.arange(n_blocks, dtype=jnp.int32)
    bcell = jnp.minimum(jnp.searchsorted(blocks_to, b, side="right").astype(jnp.int32),
                        n_keys - 1)
    first = start[bcell] + (b - blocks_to[bcell] + per_cell[bcell]) * LANES
    lane = first[:, None] + jnp.arange(LANES, dtype=jnp.int32)[None, :]   # sorted positions
    lane = jnp.where(lane < start[bcell + 1][:, None], lane, n)            # n: no particle
    strip_cell = (bcell % n_cells)[:, None] + jnp.asarray(row_shift, jnp.int32)[None, :]
    lo, hi = start[strip_cell], start[strip_cell + 3]                      # [blocks, strips]
    # the candidates: slot j of strip j // S, its (j % S)-th particle (n: none)
    W = math.ceil(n_strips * S / WORD)
    j = np.arange(W * WORD)
    strip_j = np.minimum(j // S, n_strips - 1)
    s_j = jnp.asarray(strip_j, jnp.int32)[None, :]
    cand = by_strip(lo, s_j) + jnp.asarray(j - strip_j * S, jnp.int32)
    cand = jnp.where(jnp.asarray(j < n_strips * S) & (cand < by_strip(hi, s_j)), cand, n)
    # the sorted particles' positions and codes; row n and beyond: far away
    table = jnp.concatenate([x, jnp.asarray(code, x.dtype)[:, None]], axis=1)[order]
    table = jnp.concatenate([table, jnp.asarray([[-1e6] * dim + [0.0]], x.dtype)], axis=0)
    mine = table[lane].reshape(n_blocks, 1, 1, LANES, dim + 1)
    theirs = table[cand].reshape(n_blocks, W, WORD, 1, dim + 1)
    r2 = sum((mine[..., i] - theirs[..., i]) ** 2 for i in range(dim))
    near = ((r2 < reach2) & listed_codes(mine[..., dim], theirs[..., dim])
            & (lane.reshape(n_blocks, 1, 1, LANES) != cand.reshape(n_blocks, W, WORD, 1)))
    bit = jnp.left_shift(jnp.uint32(1), jnp.arange(WORD, dtype=jnp.uint32))[:, None]
    words = jnp.sum(jnp.where(near, bit, jnp.uint32(0)), axis=2, dtype=jnp.uint32)
    # each lane's K slots: slot k holds the candidate of the row's (k+1)-th set bit:
    # its word by the words' running population counts, then a five-step search in it
    words = [words[:, w, :, None] for w in range(W)]                      # [blocks, LANES, 1]
    counts = [lax.population_count(v).astype(jnp.int32) for v in words]
    upto = functools.reduce(lambda acc, v: acc + [acc[-1] + v], counts[1:], [counts[0]])
    total = upto[-1][..., 0]                                               # [blocks, LANES]
    slot = jnp.arange(K, dtype=jnp.int32)
    w = functools.reduce(lambda acc, u: acc + (u <= slot).astype(jnp.int32), upto[:-1],
                         jnp.zeros((n_blocks, LANES, K), jnp.int32))
    pick_w = lambda vs, first: functools.reduce(   # vs[w] by selects
        lambda acc, i: jnp.where(w == i, vs[i], acc), range(1, W), first)
    r = slot - pick_w([None] + upto[:-1], jnp.zeros_like(w))   # the rank in its word
    word = pick_w(words, jnp.broadcast_to(words[0], w.shape))
    bit_at = jnp.zeros_like(r)
    for width in (16, 8, 4, 2, 1):
      low = lax.population_count(jnp.right_shift(word, bit_at.astype(jnp.uint32))
                                 & jnp.uint32((1 << width) - 1)).astype(jnp.int32)
      skip = r >= low
      r = jnp.where(skip, r - low, r)
      bit_at = jnp.where(skip, bit_at + width, bit_at)
    j = w * WORD + bit_at
    strip = jnp.minimum(j // S, n_strips - 1)
    pos = by_strip(lo, strip) + j - strip * S
    pos = jnp.where(slot < total[..., None], pos, n)
    sorted_ids = jnp.concatenate([order, jnp.full((1,), n, jnp.int32)])
    by_lane = sorted_ids[pos].reshape(n_blocks * LANES, K)
    # particle i's row is the lane of its sorted position
    own = jnp.zeros((n,), jnp.int32).at[order].set(jnp.arange(n, dtype=jnp.int32))
    rank = own - start[key]
    idx = by_lane[(blocks_to[key] - per_cell[key] + rank // LANES) * LANES + rank % LANES]
    real = b < blocks_to[-1]
    return (idx, jnp.max(jnp.where(real[:, None], hi - lo, 0)),
            jnp.max(jnp.where(lane < n, total, 0)))

  rows_jit = jax.jit(rows_of, static_argnums=(1, 2))

  def listed(x, err, S, K):
    idx, most_in_strip, most_in_row = rows_jit(x, S, K)
    return _list(idx, x, err, most_in_strip > S, most_in_row > K, S, K)

  def _list(idx, x, err, strip_full, row_full, S, K):
    err = err.update(PEC.CELL_LIST_OVERFLOW, strip_full)
    err = err.update(PEC.NEIGHBOR_LIST_OVERFLOW, row_full)
    return partition.NeighborList(idx, x, err, S, K, partition.NeighborListFormat.Dense,
                                  float(np.min(cell)), None, update_fn)

  wall_host = code

  def host_rows(x):
    """What the jitted rows compute, in NumPy on the host (the allocation: it runs once
    per list, where compiling the three jitted passes for each new particle count cost
    about a second): the fullest strip, and a function of the strip capacity S giving
    each row's pair count and its neighbours in the order ``rows_of`` lists them (the
    candidates' order: strip by strip, sorted position within a strip), by chunks of
    rows, each as wide as its fullest row (padding N)."""
    order, lo, hi, own = sorted_strips(x)

    def neighbours_of(S):
      step = max(1, (1 << 22) // (n_strips * S))      # about 4 M candidates at a time
      count, parts = np.zeros(n, np.int64), []
      for a in range(0, n, step):
        r = np.arange(a, min(a + step, n))
        pos, near = candidates(np.arange(n_strips * S), S, x[r], lo[r], hi[r],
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
    K = -(-K // row_multiple) * row_multiple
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
