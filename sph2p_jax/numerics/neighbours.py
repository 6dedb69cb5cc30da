"""Neighbour search: jax-md cell lists with a skin, boundary-boundary pairs excluded.

``allocate`` runs outside jit (it sizes the buffers); ``update`` is jittable and rebuilds
the list only when some particle has moved more than half the skin since the last build.
The rest of a list's lifecycle is here too: ``needs_rebuild`` and ``rebuild`` (a rebuild
decision that a batch of runs shares), ``saved`` and ``restore`` (checkpoints).
Methods: "sorted_cells" (cells.py: particles sorted by cell, candidates read as ranges of
consecutive cells; dense lists only; the default for them, a rebuild 2.3-4.6x cheaper
than jax-md's, docs/performance.md), "cell_list" (jax-md's cell list, any format) and "all_pairs"
(jax-md's N^2 candidates). The box handed to the cell lists is padded so that it holds
at least three cells per side: jax-md silently falls back to all pairs otherwise. All
pairs is used only when asked for, or for tiny scenes (N below ``ALL_PAIRS_BELOW``)
where it is the cheaper choice.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from sph2p_jax.numerics import cells
from sph2p_jax.physics import choices
from sph2p_jax.physics.state import BOUNDARY, EXCLUDED

ALL_PAIRS_BELOW = 160   # N below which N^2 candidates cost less than 9 cells x capacity
FORMATS = choices.NEIGHBOUR_FORMATS
METHODS = choices.NEIGHBOUR_METHODS


class NeighbourOverflow(RuntimeError):
  """The neighbour buffer overflowed and could not be regrown."""


@dataclasses.dataclass(frozen=True)
class NeighbourSearch:
  """Functions and geometry of a neighbour search (host-side object, not a pytree).

  origin [d]: world coordinates of the box corner; box [d]: box size given to jax-md;
  cutoff: 2h + skin [m]; method: "sorted_cells", "cell_list" or "all_pairs"; format: "ordered_sparse"
  (each pair once, [2, P]), "sparse" (both orders, [2, P]) or "dense" ([N, K]).
  fluid_rows: for a dense list whose particles are the fluid first and then the walls
  (as scenes build them), the number of fluid particles: the rows the right-hand side
  needs (``fluid_rows_of``); else None. row_multiple (sorted_cells): dense rows are
  allocated a multiple of this many slots wide (cells.make). ghosts [G, d] (world
  coordinates; sorted_cells only): fixed points that only query, mDBC's ghost nodes
  (walls.ghost_nodes), one per wall particle in the walls' order: the list is built
  over the particles and then the ghosts, so its rows N .. N + G - 1 list the fluid
  around each ghost (no other row lists a ghost); every method here takes and gives
  the particles' positions [N, d] alone.
  """
  allocate_fn: Callable[..., Any]
  update_fn: Callable[..., Any]
  origin: np.ndarray
  box: np.ndarray
  cutoff: float
  skin: float
  method: str
  format: str
  capacity_multiplier: float
  fluid_rows: int | None = None
  row_multiple: int = 1
  ghosts: np.ndarray | None = None

  @property
  def each_pair_once(self) -> bool:
    return self.format == "ordered_sparse"

  def _points(self, position):
    """The positions the list is built over: the particles', then the ghosts' (leading
    batch axes of ``position`` broadcast over the ghosts)."""
    if self.ghosts is None:
      return position
    g = jnp.asarray(self.ghosts, position.dtype)
    g = jnp.broadcast_to(g, position.shape[:-2] + g.shape)
    return jnp.concatenate([position, g], axis=-2)

  def allocate(self, position, extra_capacity: int = 0, strip_growth: float = 1.0):
    """A new list for ``position`` (not jittable); strip_growth (sorted_cells only):
    strips that many times longer than a plain allocation's."""
    position = self._points(jnp.asarray(position))
    extra = {"strip_growth": strip_growth} if self.method == "sorted_cells" else {}
    return self.allocate_fn(position - jnp.asarray(self.origin, position.dtype),
                            extra_capacity=extra_capacity, **extra)

  def allocate_grown(self, position, growth: float = 1.0):
    """A new list for ``position`` with ``growth`` times the room of a plain allocation
    (which already holds capacity_multiplier times the fullest row, or times the pairs):
    a dense list's rows, or a sparse list's pair buffer, that much longer, and with
    sorted_cells its strips too (a strip that fills within a chunk overflows the list
    as a row does). The retry after an overflow (driver.Runner.run_chunk). Not
    jittable."""
    nbrs = self.allocate(position)
    if growth <= 1.0:
      return nbrs
    width = nbrs.idx.shape[-1]          # slots of a dense row, or pairs of a sparse buffer
    # jax-md's extra_capacity is per particle: added to each dense row, N times to a sparse buffer
    n = max(nbrs.reference_position.shape[0], 1)
    per_particle = width if self.format == "dense" else width / n
    return self.allocate(position, extra_capacity=int(math.ceil((growth - 1.0) * per_particle)),
                         strip_growth=growth)

  def allocate_for_rollout(self, position, capacity: float):
    """A list with room for a whole rollout from ``position``, as a differentiated
    rollout needs (it cannot reallocate inside the gradient; calibrate.Problem, which
    grows ``capacity`` 1.5x and starts again if the rollout overflows): each particle
    (capacity - 1) times the mean stored pairs a particle, plus one, more than a plain
    allocation (dense: rows that much wider; sparse: N times as many more pairs): the
    calibration's rule since it was written. ``allocate_grown``'s rule (the row width
    times the factor) would widen its rows (about 86 -> 92 slots at dp 0.02), which the
    gradient's cost was not measured at. Not jittable."""
    n = max(int(position.shape[0]), 1)
    extra = int(math.ceil((capacity - 1.0) * pair_count(self.allocate(position)) / n)) + 1
    return self.allocate(position, extra_capacity=max(extra, 1))

  def update(self, position, nbrs):
    """The list for ``position``, rebuilt only if needed (jittable)."""
    position = self._points(position)
    return self.update_fn(position - jnp.asarray(self.origin, position.dtype), nbrs)

  # --- the list's lifecycle beyond allocate / update: a rebuild decision that a batch
  # of runs can share, and save / restore for checkpoints ---------------------------

  def needs_rebuild(self, position, nbrs):
    """jax-md's own test (jittable): has some particle moved more than half the skin
    since ``nbrs`` was built? ``position`` and ``nbrs`` may carry leading batch axes
    (the answer is then for the whole batch: any member)."""
    return cells.moved_beyond_half_skin(
        self._points(position) - jnp.asarray(self.origin, position.dtype),
        nbrs.reference_position, self.skin)

  def rebuild(self, position, nbrs):
    """The list for ``position``, rebuilt whatever the particles moved (jittable).

    jax-md's update rebuilds only when its own test says so; a reference position
    farther than the skin from every particle makes that test true.
    """
    far = dataclasses.replace(nbrs, reference_position=self._points(position)
                              - jnp.asarray(self.origin, position.dtype)
                              + (4.0 * self.skin + 1.0))
    return self.update(position, far)

  def restore(self, saved: dict):
    """The list as ``saved(nbrs, search)`` gave it (pairs, reference positions,
    capacities); not jittable. A list is first allocated (for jax-md's static functions: cell-list
    builder, update rule); its arrays and capacities are then replaced by the saved
    ones, so the chunks compiled for it have the original shapes. Raises ValueError
    (one line) when the saved list cannot be this search's."""
    partition, _ = _jax_md()
    if saved.get("format") and saved["format"] != self.format:
      raise ValueError(f"the saved neighbour list is {saved['format']}, the search "
                       f"builds {self.format}")
    if saved.get("method") and saved["method"] != self.method:
      raise ValueError(f"the saved neighbour list was built by the method "
                       f"{saved['method']}, the search uses {self.method}: set "
                       f"numerics.neighbour_method = \"{saved['method']}\" to go on "
                       "with it")
    ref = jnp.asarray(saved["reference_position"])       # the list's points, shifted
    template = self.allocate_fn(ref, extra_capacity=0)
    if (template.cell_list_capacity is None) != (saved["cell_list_capacity"] is None):
      raise ValueError("the saved neighbour list and the search differ in their use of "
                       "a cell list")
    idx = jnp.asarray(saved["idx"])
    if idx.ndim != template.idx.ndim or idx.shape[:-1] != template.idx.shape[:-1]:
      raise ValueError(f"the saved neighbour list has shape {tuple(idx.shape)}, the "
                       f"search's {tuple(template.idx.shape)}")
    err = partition.PartitionError(jnp.asarray(saved["error_code"],
                                               template.error.code.dtype))
    return dataclasses.replace(template, idx=idx, reference_position=ref, error=err,
                               max_occupancy=saved["max_occupancy"],
                               cell_list_capacity=saved["cell_list_capacity"])


def saved(nbrs, search: NeighbourSearch | None = None) -> dict:
  """What ``NeighbourSearch.restore`` needs to give ``nbrs`` back exactly (host arrays
  and ints; format and method those of ``search``, "" without one)."""
  return {"idx": np.asarray(nbrs.idx),
          "reference_position": np.asarray(nbrs.reference_position),
          "max_occupancy": int(nbrs.max_occupancy),
          "cell_list_capacity": (None if nbrs.cell_list_capacity is None
                                 else int(nbrs.cell_list_capacity)),
          "error_code": int(np.asarray(nbrs.error.code)),
          "format": search.format if search is not None else "",
          "method": search.method if search is not None else ""}


def without_excluded(idx, kind, layout: str):
  """The list ``idx`` (any layout) with every pair that holds an excluded particle
  (kind EXCLUDED, health.exclude) turned into padding, and an excluded particle's own
  dense row all padding: what every pass over the pairs then sees (jittable). Rows past
  the particles' (mDBC's ghost nodes, a wall's) are kept but for their entries."""
  n = kind.shape[0]
  out = jnp.concatenate([kind == EXCLUDED, jnp.ones((1,), bool)])   # index n: padding
  if layout == "dense":
    rows = jnp.zeros((idx.shape[0],), bool).at[:n].set(kind == EXCLUDED)
    return jnp.where(out[idx] | rows[:, None], n, idx)
  return jnp.where((out[idx[0]] | out[idx[1]])[None], n, idx)


def overflowed(nbrs) -> bool:
  """True if the last build lost neighbours (cell or pair buffer full). Host-side."""
  return bool(nbrs.did_buffer_overflow)


def _as_pairs(nbrs):
  """(a, b) index arrays of any layout, padding included (host-side)."""
  idx = np.asarray(nbrs.idx)
  n = nbrs.reference_position.shape[0]
  if idx.shape[0] == n and idx.ndim == 2 and idx.shape[0] != 2:
    return np.repeat(np.arange(n), idx.shape[1]), idx.ravel(), n
  return idx[0], idx[1], n


def pair_count(nbrs) -> int:
  """Number of stored (ordered or unordered, as the layout keeps them) pairs (host-side)."""
  a, b, n = _as_pairs(nbrs)
  return int(np.sum((a < n) & (b < n)))


def _jax_md():
  """jax-md's ``partition`` and ``space`` modules, imported without its package __init__.

  ``import jax_md`` imports every submodule (energy, nn with e3nn, rigid_body...): about
  10 s of start-up on a 2-core machine, for two modules that take 0.15 s. Unless jax_md is
  already imported, a bare package object stands in while the two load, and is removed
  again: a later ``import jax_md`` runs the real __init__, which reuses these modules.
  """
  import importlib.util
  import sys
  import types
  if "jax_md" not in sys.modules:
    spec = importlib.util.find_spec("jax_md")
    if spec is not None and spec.submodule_search_locations:
      bare = types.ModuleType("jax_md")
      bare.__path__ = list(spec.submodule_search_locations)
      bare.__spec__ = spec
      sys.modules["jax_md"] = bare
      try:
        from jax_md import partition, space
      finally:
        if sys.modules.get("jax_md") is bare:
          del sys.modules["jax_md"]
      return partition, space
  from jax_md import partition, space
  return partition, space


def make_search(kind, lo, hi, h: float, skin: float, *, fmt: str = "ordered_sparse",
                capacity_multiplier: float = 1.25, method: str = "auto",
                row_multiple: int = 1, ghosts=None) -> NeighbourSearch:
  """A neighbour search for particles that stay inside [lo, hi] (world coordinates).

  kind [N]: particle kinds (boundary-boundary pairs are masked); h: smoothing length;
  skin: extra radius [m] (jax-md's dr_threshold); method: one of METHODS ("auto":
  all pairs below ALL_PAIRS_BELOW particles, else sorted_cells for a dense list and
  jax-md's cell_list for the sparse ones; sorted_cells for a dense list with ghosts); row_multiple (sorted_cells): rows a multiple
  of this many slots wide (cells.make); ghosts [G, d] (world coordinates, dense
  sorted_cells lists only): query points after the particles (``NeighbourSearch``).
  """
  partition, space = _jax_md()

  if fmt not in FORMATS:
    raise ValueError(f"neighbour format must be one of {FORMATS}, got {fmt!r}")
  kind = np.asarray(kind)
  n = kind.size
  cutoff = 2.0 * h
  cell = cutoff + skin
  lo, hi = np.asarray(lo, float), np.asarray(hi, float)
  origin = lo - cell
  box = np.maximum(hi - lo + 2.0 * cell, 3.05 * cell)
  if method == "auto":           # ghost nodes' rows: sorted_cells whatever the count
    method = ("sorted_cells" if fmt == "dense" and (ghosts is not None or
                                                    n >= ALL_PAIRS_BELOW)
              else "all_pairs" if n < ALL_PAIRS_BELOW else "cell_list")
  if method not in METHODS or method == "auto":
    raise ValueError(f"neighbour method must be one of {METHODS}, got {method!r}")
  if method == "sorted_cells" and fmt != "dense":
    raise ValueError(f"neighbour method sorted_cells builds dense lists only, the "
                     f"format is {fmt!r}: set numerics.neighbour_format = \"dense\" or "
                     "numerics.neighbour_method = \"cell_list\"")
  if method != "all_pairs" and not np.all(cell < box / 3.0):
    raise AssertionError("padded box still too small for a cell list")  # cannot happen
  code = (kind == BOUNDARY).astype(np.int32) * cells.WALL_CODE
  if ghosts is not None:
    ghosts = np.asarray(ghosts, float).reshape(-1, lo.size)
    if method != "sorted_cells":
      raise ValueError(f"ghost nodes (walls.model = \"mdbc\") need the sorted_cells "
                       f"neighbour method, not {method!r}: set numerics.neighbour_format "
                       "= \"dense\" and numerics.neighbour_method = \"auto\"")
    code = np.concatenate([code, np.full(len(ghosts), cells.GHOST_CODE, np.int32)])
  if method == "sorted_cells":
    allocate_fn, update_fn = cells.make(box, cutoff, skin, code,
                                        capacity_multiplier, partition, row_multiple)
  else:
    allocate_fn, update_fn = _jax_md_lists(partition, space, kind, box, cutoff, skin,
                                           capacity_multiplier, fmt, method)
  return NeighbourSearch(allocate_fn, update_fn, origin, box, cutoff, skin, method,
                         fmt, capacity_multiplier,
                         fluid_rows_of(kind) if fmt == "dense" else None,
                         row_multiple if method == "sorted_cells" else 1, ghosts)


def _jax_md_lists(partition, space, kind, box, cutoff, skin, capacity_multiplier, fmt,
                  method):
  """jax-md's (allocate, update) for ``kind`` [N] in ``box``, boundary-boundary pairs
  masked; method "cell_list" or "all_pairs"."""
  n = kind.size
  bnd = jnp.asarray(kind == BOUNDARY)
  bnd_pad = jnp.concatenate([bnd, jnp.zeros((1,), bool)])

  def mask_boundary_pairs(idx):
    both = bnd[:, None] & bnd_pad[jnp.minimum(idx, n)]
    return jnp.where(both, n, idx)

  displacement, _ = space.free()
  fmt_enum = {"ordered_sparse": partition.OrderedSparse, "sparse": partition.Sparse,
              "dense": partition.Dense}[fmt]
  fns = partition.neighbor_list(
      displacement, jnp.asarray(box), r_cutoff=cutoff, dr_threshold=skin,
      capacity_multiplier=capacity_multiplier, format=fmt_enum,
      disable_cell_list=(method == "all_pairs"),
      custom_mask_function=mask_boundary_pairs)
  return fns.allocate, fns.update


def rows_into(values, rows: slice, n: int):
  """values of the rows ``rows`` (a slice of 0..n) as an [n, ...] array, 0 elsewhere."""
  start, stop, _ = rows.indices(n)
  if start == 0 and stop == n:
    return values
  pad = [(start, n - stop)] + [(0, 0)] * (values.ndim - 1)
  return jnp.pad(values, pad)


def check_rows(search: NeighbourSearch, kind) -> None:
  """Raises ValueError where ``kind`` [N] (or [B, N]) is not the order the search's
  ``fluid_rows`` was made for (a state reordered after its search was made: make the
  search from the reordered kinds)."""
  if search.fluid_rows is None:
    return
  kind = np.asarray(kind)
  if kind.ndim > 1:
    kind = kind.reshape(-1, kind.shape[-1])[0]
  if fluid_rows_of(kind) != search.fluid_rows:
    raise ValueError(f"the neighbour search was made for {search.fluid_rows} fluid "
                     "particles followed by the walls; this state's particles are in "
                     "another order: make the search from this state's kinds")


def fluid_rows_of(kind) -> int | None:
  """The number of fluid particles if ``kind`` lists every fluid particle before every
  wall particle (scene.build's order), else None. A dense list's first that many rows
  are then the fluid's: the wall rows' rates, which a wall other than DBC does not
  use, need not be computed (rhs.pair_sums), and the wall-pressure pass needs only the
  wall rows."""
  kind = np.asarray(kind)
  nf = int(np.sum(kind != BOUNDARY))
  if nf == kind.size or not np.all(kind[nf:] == BOUNDARY):
    return None
  return nf


def brute_force_pairs(position, kind, cutoff: float) -> set:
  """The set of pairs (i < j) closer than ``cutoff``, boundary-boundary excluded (NumPy)."""
  x = np.asarray(position, float)
  kind = np.asarray(kind)
  d2 = np.sum((x[:, None, :] - x[None, :, :]) ** 2, axis=-1)
  i, j = np.nonzero(np.triu(d2 < cutoff**2, k=1))
  keep = ~((kind[i] == BOUNDARY) & (kind[j] == BOUNDARY))
  return set(zip(i[keep].tolist(), j[keep].tolist()))


def pair_set(nbrs, position=None, cutoff: float | None = None) -> set:
  """Pairs (i < j) stored in a jax-md sparse list, optionally cut at ``cutoff``."""
  a, b, n = _as_pairs(nbrs)
  keep = (a < n) & (b < n)
  a, b = a[keep], b[keep]
  if position is not None and cutoff is not None:
    x = np.asarray(position, float)
    close = np.sum((x[a] - x[b]) ** 2, axis=-1) < cutoff**2
    a, b = a[close], b[close]
  return set(zip(np.minimum(a, b).tolist(), np.maximum(a, b).tolist()))


def reduce_pairs(per: dict, pairs, layout: str, n: int, fn: Callable,
                 rows: slice | None = None) -> list:
  """Per-particle sums over the listed pairs, in any of the three layouts.

  per: per-particle fields (arrays [N] or tuples of [N] components); fn(A, B, valid)
  -> a list of arrays, what side B adds to side A, where A and B hold the gathered
  fields of the two sides (any leading shape) and valid masks padding. Returns the list
  of [N] sums: for "dense" over each row, for "sparse" onto the first index, for
  "ordered_sparse" onto both (fn evaluated once in each direction). rows (dense only):
  a slice of the rows to sum, the others 0 (for sums that are 0 outside them).
  """
  take = lambda idx: jax.tree.map(lambda v: v[idx], per)     # as rhs.pair_sums gathers
  if layout == "dense":
    rows = rows or slice(0, n)
    b = pairs[rows]
    valid = b < n
    A = jax.tree.map(lambda v: v[rows, None], per)
    sums = [jnp.sum(c, axis=1) for c in fn(A, take(jnp.where(valid, b, 0)), valid)]
    return [rows_into(c, rows, n) for c in sums]
  a, b = pairs[0], pairs[1]
  valid = (a < n) & (b < n)
  a, b = jnp.where(valid, a, 0), jnp.where(valid, b, 0)
  A, B = take(a), take(b)
  out = [jax.ops.segment_sum(c, a, num_segments=n) for c in fn(A, B, valid)]
  if layout == "ordered_sparse":
    out = [o + jax.ops.segment_sum(c, b, num_segments=n)
           for o, c in zip(out, fn(B, A, valid))]
  return out
