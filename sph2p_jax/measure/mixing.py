"""Interface mixing index: how many particles sit inside the other phase. Jittable.

For each fluid particle a, count its fluid neighbours b != a with |r_ab| < 2h (walls are
not counted) and the share of them that belong to the other phase. A particle is
*mixed* when that share is above one half (its neighbourhood is mostly the other phase):
an air particle among water, or a water particle among air. Particles on a clean
interface are not mixed: an air particle dp/2 above a flat water surface sees less than
half water within 2h, and so does a water particle dp/2 below it. Isolated particles
(no fluid neighbour) are not mixed.

    air       mixed air particles / air particles
    water     mixed water particles / water particles
    combined  all mixed particles / all fluid particles

(each 0 when its denominator is 0; a single-phase scene gives 0 everywhere).
``interface_gap`` (host side, on a snapshot): how far the air stands off the water.

Neighbours come from a jax-md list passed in (``neighbours.make_search(...).allocate`` /
``update``; any layout: "dense" [N, K] rows, "sparse" or "ordered_sparse" [2, P], padding
index N), cut at 2h since a list holds its skin too; without one, a dense all-pairs
distance matrix is used, which is allowed only for N <= ``ALL_PAIRS_MAX``.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sph2p_jax.physics.state import AIR, BOUNDARY, EXCLUDED, FLUID, WATER

ALL_PAIRS_MAX = 4096   # N^2 distances: 16.8 M pairs, ~130 MB of float64 at most


class MixingIndex(NamedTuple):
  """Fractions in [0, 1] (arrays []): mixed air, mixed water, all mixed fluid."""
  air: jax.Array
  water: jax.Array
  combined: jax.Array


def neighbour_counts(state, physics, pairs=None, layout: str = "dense"):
  """(fluid neighbours [N], other-phase fluid neighbours [N]) within 2h, self excluded."""
  n = state.n
  fluid = state.kind == FLUID
  air = state.phase == AIR
  cut2 = (2.0 * physics.h) ** 2
  x = state.position
  dtype = x.dtype
  if pairs is None:
    if n > ALL_PAIRS_MAX:
      raise ValueError(f"all-pairs mixing index is for N <= {ALL_PAIRS_MAX} particles "
                       f"(got {n}): pass a neighbour list")
    d = x[:, None, :] - x[None, :, :]
    close = (jnp.sum(d * d, axis=-1) < cut2) & ~jnp.eye(n, dtype=bool)
    live = close & fluid[None, :]
    other = live & (air[:, None] != air[None, :])
    return jnp.sum(live, axis=1).astype(dtype), jnp.sum(other, axis=1).astype(dtype)
  if layout == "dense":
    b = pairs
    valid = b < n
    bb = jnp.where(valid, b, 0)
    d = x[:, None, :] - x[bb]
    live = valid & (jnp.sum(d * d, axis=-1) < cut2) & fluid[bb] & (bb != jnp.arange(n)[:, None])
    other = live & (air[:, None] != air[bb])
    return jnp.sum(live, axis=1).astype(dtype), jnp.sum(other, axis=1).astype(dtype)
  if layout not in ("sparse", "ordered_sparse"):
    raise ValueError(f"layout must be dense, sparse or ordered_sparse, got {layout!r}")
  a, b = pairs[0], pairs[1]
  valid = (a < n) & (b < n)
  a = jnp.where(valid, a, 0)
  b = jnp.where(valid, b, 0)
  d = x[a] - x[b]
  close = valid & (jnp.sum(d * d, axis=-1) < cut2) & (a != b)
  diff = air[a] != air[b]
  # a receives b when b is fluid; in ordered_sparse each pair is stored once: b receives a
  to_a = (close & fluid[b]).astype(dtype)
  live = jax.ops.segment_sum(to_a, a, num_segments=n)
  other = jax.ops.segment_sum(to_a * diff, a, num_segments=n)
  if layout == "ordered_sparse":
    to_b = (close & fluid[a]).astype(dtype)
    live = live + jax.ops.segment_sum(to_b, b, num_segments=n)
    other = other + jax.ops.segment_sum(to_b * diff, b, num_segments=n)
  return live, other


def mixed_particles(state, physics, pairs=None, layout: str = "dense"):
  """[N] bool: fluid particles whose fluid neighbours are mostly the other phase."""
  live, other = neighbour_counts(state, physics, pairs, layout)
  fluid = state.kind == FLUID
  return fluid & (live > 0) & (2.0 * other > live)


def mixing_index(state, physics, pairs=None, layout: str = "dense") -> MixingIndex:
  """The mixing index of ``state`` (see the module doc). Jittable; physics.h is static.

  pairs: ``nbrs.idx`` of a jax-md list for ``state.position`` in ``layout``; None: all
  pairs (N <= ALL_PAIRS_MAX).
  """
  mixed = mixed_particles(state, physics, pairs, layout)
  fluid = state.kind == FLUID
  air = fluid & (state.phase == AIR)
  water = fluid & (state.phase == WATER)
  dtype = state.position.dtype

  def frac(num, den):
    num, den = jnp.sum(num).astype(dtype), jnp.sum(den).astype(dtype)
    return jnp.where(den > 0, num / jnp.maximum(den, 1.0), 0.0)

  return MixingIndex(frac(mixed & air, air), frac(mixed & water, water), frac(mixed, fluid))


_mixing_all_pairs = jax.jit(mixing_index)
_mixing_listed = jax.jit(mixing_index, static_argnames="layout")


def mixing_index_of(state, physics, search=None) -> MixingIndex:
  """Host-side convenience: all pairs for small N, else a fresh list from ``search``."""
  if state.n <= ALL_PAIRS_MAX:
    return _mixing_all_pairs(state, physics)
  if search is None:
    raise ValueError(f"{state.n} particles: pass a neighbour search (make_search)")
  nbrs = search.allocate(state.position)
  return _mixing_listed(state, physics, nbrs.idx, layout=search.format)


def entrapped_air(position, phase, kind, dp: float, up: int = -1,
                  min_water: int = 3) -> np.ndarray:
  """[N] bool: the air particles enclosed by water from above and below.

  An air particle counts when, in its column of width 2 dp along the other axes, at
  least ``min_water`` water particles lie above it and as many below it: the pocket under
  a plunging wave. Air above the free surface, between water and the lid, or under a
  few drops of spray does not count. Host side (NumPy), on a snapshot.
  """
  x = np.asarray(position, float)
  fluid = np.asarray(kind) == FLUID
  phase = np.asarray(phase)
  water = fluid & (phase == WATER)
  air = fluid & (phase == AIR)
  dim = x.shape[1]
  up = up % dim
  lateral = [i for i in range(dim) if i != up]
  col = np.floor(x[:, lateral] / (2.0 * dp)).astype(np.int64)
  _, column = np.unique(col, axis=0, return_inverse=True)
  column = column.ravel()
  inside = np.zeros(len(x), bool)
  for c in np.unique(column[air]):
    in_col = column == c
    y_water = np.sort(x[in_col & water, up])
    if y_water.size < 2 * min_water:
      continue
    ia = np.nonzero(in_col & air)[0]
    below = np.searchsorted(y_water, x[ia, up])
    inside[ia[(below >= min_water) & (y_water.size - below >= min_water)]] = True
  return inside


class InterfaceGap(NamedTuple):
  """The spacing across the air-water interface, in dp (floats; NaN without one): over
  the interface's pairs (``interface_gap``), the median, 10th and 90th percentile
  distance, and their count."""
  median: float
  p10: float
  p90: float
  count: int


def interface_gap(position, phase, kind, dp: float, within: float = 3.0) -> InterfaceGap:
  """How far the air stands off the water (host side, NumPy and SciPy, on a snapshot).

  The interface's pairs are the mutual nearest neighbours across it: a water particle and
  an air particle, each the other's nearest of its phase, less than ``within`` dp apart
  (the rows behind the interface's first ones have a nearer partner, so they do not
  count). On the lattice the scenes start from the pairs are dp apart (median 1.0); an
  interface whose pressure terms push the phases apart opens a gap (median above 1).
  """
  from scipy.spatial import cKDTree
  x = np.asarray(position, float)
  fluid = np.asarray(kind) == FLUID
  phase = np.asarray(phase)
  water, air = x[fluid & (phase == WATER)], x[fluid & (phase == AIR)]
  if len(water) == 0 or len(air) == 0:
    return InterfaceGap(float("nan"), float("nan"), float("nan"), 0)
  d_w, nearest_air = cKDTree(air).query(water)
  _, nearest_water = cKDTree(water).query(air)
  mutual = nearest_water[nearest_air] == np.arange(len(water))
  d = d_w[mutual & (d_w < within * dp)] / dp
  if d.size == 0:
    return InterfaceGap(float("nan"), float("nan"), float("nan"), 0)
  return InterfaceGap(float(np.median(d)), float(np.percentile(d, 10)),
                      float(np.percentile(d, 90)), int(d.size))


VOID_DISTANCE = 0.9     # x dp: a lattice point this far from every water and wall particle is void
OPEN_BAND = 2.5         # x dp: a void region reaching this near the top is open


def enclosed_void(position, phase, kind, dp: float, up: int = -1,
                  top: float | None = None) -> np.ndarray:
  """[M, d] the points of a dp lattice that no water or wall holds and that the water and
  the walls close off from the air above: the pocket under a plunging wave, read from the
  water alone, so that a single-phase run (whose pocket is empty space) and a two-phase
  one (whose pocket holds air) are measured alike.

  The lattice spans the particles' bounding box (walls included) and upwards to ``top``
  [m] (the tank's top as built: under a lid its inner face; default the highest
  particle), dp apart from its lowest corner; a point is void where its nearest water or
  wall particle is farther than VOID_DISTANCE dp (inside water no point of a lattice of
  dp is farther than 0.71 dp from a particle of a lattice of dp; a void's edge row, dp
  from the water, counts). The void points fall into connected regions (neighbours
  along the axes); a region that reaches within OPEN_BAND dp of ``top`` is the air over
  the water, and so is a gap under spray or a pocket not yet closed; a region of fewer
  than 2^d points is a gap between particles; the others are enclosed. Host side
  (NumPy and SciPy), on a snapshot."""
  from scipy import ndimage
  from scipy.spatial import cKDTree
  x = np.asarray(position, float)
  kind, phase = np.asarray(kind), np.asarray(phase)
  solid = ((kind == FLUID) & (phase == WATER)) | (kind == BOUNDARY)   # not the excluded
  dim = x.shape[1]
  if not np.any((kind == FLUID) & (phase == WATER)):
    return np.zeros((0, dim))
  up = up % dim
  present = x[kind != EXCLUDED]                # an excluded particle may lie off the tank
  lo, hi = present.min(axis=0), present.max(axis=0)
  if top is not None:
    hi[up] = top
  shape = tuple(int(np.floor((hi[i] - lo[i]) / dp + 1e-9)) + 1 for i in range(dim))
  axes = [lo[i] + dp * np.arange(shape[i]) for i in range(dim)]
  pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)
  dist, _ = cKDTree(x[solid]).query(pts, distance_upper_bound=VOID_DISTANCE * dp)
  void = ~np.isfinite(dist).reshape(shape)
  if not void.any():
    return np.zeros((0, dim))
  labels, _ = ndimage.label(void)
  height = np.asarray(axes[up])
  near_top = np.moveaxis(labels, up, -1)[..., height >= hi[up] - OPEN_BAND * dp]
  sizes = np.bincount(labels.ravel())
  small = np.nonzero(sizes < 2 ** dim)[0]        # a gap between particles, not a pocket
  enclosed = void & ~np.isin(labels, np.unique(near_top[near_top > 0])) & \
      ~np.isin(labels, small)
  return pts[enclosed.ravel()]


def enclosed_void_area(position, phase, kind, dp: float, up: int = -1,
                       top: float | None = None) -> float:
  """The area (2-D, m^2; volume in 3-D) of ``enclosed_void``: each point stands for dp^d."""
  return len(enclosed_void(position, phase, kind, dp, up, top)) * \
      dp ** np.asarray(position).shape[1]


def entrapped_air_area(position, phase, kind, dp: float, up: int = -1,
                       min_water: int = 3, volume: float | None = None) -> float:
  """The area (2-D, m^2; volume in 3-D) of air enclosed by water from above and below
  (``entrapped_air``); each particle stands for ``volume`` (default dp^d; a coarser air
  lattice's cell: io.scene.air_volume)."""
  inside = entrapped_air(position, phase, kind, dp, up, min_water)
  if volume is None:
    volume = dp ** np.asarray(position).shape[1]
  return int(inside.sum()) * volume
