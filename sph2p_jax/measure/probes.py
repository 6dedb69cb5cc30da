"""Probes: jittable, differentiable functions of the state (outside the physics).

pressure_probe  the fluid pressure at a point, by one of two methods:
                "extrapolated" (default), what a wall sensor reads: the fluid pressure
                carried hydrostatically to the point and Shepard-averaged,
                p(x) = sum_b V_b [p_b + rho_b g . (x - x_b)] W(x - x_b) / sum_b V_b W,
                the wall pressure of Adami et al. (2012, eq. 27) evaluated at the sensor;
                the point may lie on the wall. "interpolated": DualSPHysics' MeasureTool,
                p(x) = sum_b V_b p_b W / sum_b V_b W, at a point moved h into the tank
                along the wall's inward normal (where the kernel support is complete
                enough to interpolate). Two-phase, either sums over the water particles
                where the point is wet (water fraction >= 1/2), else over the air;
                single-phase, where the point is not wet the reading is at least the
                ambient (no tension where the water only touches the sensor, or above
                the water).
                Reports gauge pressure: p - p_ambient, with p_ambient = p_background, or
                (two-phase) the air pressure interpolated at the ambient point (below the
                lid, see ambient_point; p_background where scene.air_top leaves the air
                a free surface). With a face (probes.pressure[].diameter): the mean of
                that reading over a circular transducer's face on the wall
                (``sensor_face``), as a sensor of that size reads.
level_probe     the wetted length of the vertical line x (where the water fraction is
                at least 1/2, linear between samples: ``wetted_length``), as a wire
                wave gauge reads it; two-phase,
                phi = sum_water V W / sum_fluid V W where the particles (walls too) fill
                at least half the kernel, else (empty space above an air that fills the
                tank only to scene.air_top) and single-phase, phi = sum_water V W /
                (1 - sum_walls V W) (the filling of the kernel's part outside the
                walls, 1 inside water also beside a wall, 1/2 at a free surface),
                sampled every dp/4 (DualSPHysics' gauges use the same 1/2 rule); in
                3-D the line at (x, y), y mid-tank unless given.
velocity_probe  a component of the fluid velocity at a point, Shepard-interpolated,
                sum_b V_b v_b W / sum_b V_b W (DualSPHysics' GaugeVel); two-phase over
                the water where the point is wet (water fraction >= 1/2), else over the
                air; 0 where no fluid particle is within 2 h.
force_probe     the force of the fluid's pressure on a patch of a tank wall (a segment in
                2-D, N/m; a rectangle in 3-D, N): the "extrapolated" reading integrated
                over it, each particle's gauge pressure taken as at least 0 by default
                (DualSPHysics' ComputeForces sums the forces on a wall's particles
                instead; a fixed wall's pressure force is the same quantity).
maxz_probe      the height of the highest water particle within distlimit (measured
                across the vertical, in the horizontal) of a vertical line from its foot
                up to foot + height; the foot's height where no water is there
                (DualSPHysics' GaugeMaxZ, which takes any fluid: here the water alone,
                so that the air filling a two-phase tank is not read). A run-up gauge
                on a wall, or the tip of a jet over a point.
front_probe     the leading edge x of the water body: water particles are counted in
                columns 2 dp wide; from the leftmost column holding at least
                ``min_particles`` the front runs over the contiguous such columns; spray
                (isolated particles ahead) is ignored.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sph2p_jax.physics import choices, kernel
from sph2p_jax.physics.params import Physics
from sph2p_jax.physics.eos import particle_fields
from sph2p_jax.io.config import ConfigError, faces_of, velocity_columns
from sph2p_jax.io.scene import built_tank
from sph2p_jax.io.spec import RunSpec, of as spec_of
from sph2p_jax.physics.state import AIR, BOUNDARY, EXCLUDED, FLUID, WATER

PRESSURE_METHODS = choices.PRESSURE_METHODS


def _weights(state, point, physics: Physics, mask):
  d = state.position - jnp.asarray(point, state.position.dtype)
  r = kernel.safe_sqrt(jnp.sum(d * d, axis=-1))
  w = kernel.value(r, physics.h, physics.dim) * (r < 2.0 * physics.h)
  return jnp.where(mask, state.mass / state.density * w, 0.0)


def wall_offset_point(point, tank, offset: float):
  """Moves a point lying on a tank wall by ``offset`` along the inward normal."""
  p = np.asarray(point, float).copy()
  for i, side in faces_of(p, tank):
    p[i] = offset if side == 0.0 else side - offset
  return p


def _shepard(state, point, physics: Physics, phase, values, empty):
  """sum_b V_b values_b W / sum_b V_b W over the fluid (of ``phase`` where given) at
  ``point``; ``empty`` where no such particle is within 2 h."""
  mask = state.kind == FLUID
  if phase is not None:
    mask = mask & (state.phase == phase)
  w = _weights(state, point, physics, mask)
  den = jnp.sum(w)
  return jnp.where(den > 0.0, jnp.sum(w * values) / jnp.where(den > 0.0, den, 1.0), empty)


def _by_wetting_phase(state, pt, physics: Physics, read, dry_floor=None):
  """``read(phase)`` at one point ``pt``: single-phase over the fluid (phase None);
  two-phase over the water where the water fraction is at least 1/2 (wet), else over the
  air (a mixture average would dilute the water's reading with the air's, which SPH does
  not hold continuous across the interface). ``dry_floor``: single-phase, where the point
  is not wet the reading is at least this (a pressure sensor the water only touches, or
  above the water, feels no tension: the fluid's pressure carried up to it from the water
  below read -1.5 kPa 0.15 m above still water before 2026-12-25; where the water touches
  it, at an impact's first contact, it reads what it did)."""
  if not physics.two_phase:
    value = read(None)
    if dry_floor is None:
      return value
    wet = water_fraction(state, pt[None, :], physics)[0] >= 0.5
    return jnp.where(wet, value, jnp.maximum(value, dry_floor))
  wet = water_fraction(state, pt[None, :], physics)[0] >= 0.5
  return jnp.where(wet, read(WATER), read(AIR))


def interpolated_pressure(state, point, physics: Physics, phase=None,
                          extrapolate: bool = False, floor=None, empty=0.0):
  """Shepard-normalised fluid pressure at ``point`` [Pa] (absolute, not gauge); with
  ``extrapolate`` each particle's pressure is carried to the point hydrostatically; with
  ``floor`` [Pa] each particle's contribution is at least that (a wall sensor does not
  feel the fluid's tension). ``empty`` [Pa]: the reading where no fluid particle is
  within 2 h of the point."""
  p = particle_fields(state, physics).pressure
  if extrapolate:   # p_b + rho_b g . (x - x_b)  (Adami et al. 2012, eq. 27)
    p = p + state.density * ((point - state.position) @ physics.gravity)
  if floor is not None:
    p = jnp.maximum(p, floor)
  return _shepard(state, point, physics, phase, p, empty)


def pressure_probe(point, physics: Physics, ambient_point=None,
                   method: str = "extrapolated", clip_negative: bool = False,
                   face=None, batch: int = 32):
  """fn(state) -> gauge pressure [Pa] at ``point`` (for "interpolated", already offset
  off the wall; for "extrapolated", the sensor point itself). ``face``: (points [M, d],
  weights [M] summing to 1), a sensor's face (``sensor_face``, its points placed as
  ``point`` is): the reading is the weighted mean over them, read ``batch`` at a time."""
  if method not in PRESSURE_METHODS:
    raise ValueError(f"pressure probe method must be one of {PRESSURE_METHODS}, "
                     f"got {method!r}")
  point = jnp.asarray(point)
  extrapolate = method == "extrapolated"
  if face is not None:
    pts, wts = jnp.asarray(face[0]), jnp.asarray(face[1])

  def fn(state):
    ref = _ambient(state, physics, ambient_point)
    if face is None:
      return _gauge(state, point.astype(state.position.dtype), ref, physics, extrapolate,
                    clip_negative)
    one = lambda pt: _gauge(state, pt, ref, physics, extrapolate, clip_negative)
    p = jax.lax.map(one, pts.astype(state.position.dtype), batch_size=batch)
    return jnp.sum(wts.astype(p.dtype) * p)

  return fn


def sensor_face(point, axis: int, diameter: float, spacing: float):
  """The sample points of a circular transducer face and each one's share of its area
  (the weights sum to 1): the face, of ``diameter``, is centred at ``point`` on the
  tank face normal to ``axis``. 2-D: the disk seen edge-on, strips of at most
  ``spacing`` along the wall, each weighted by the disk's area in it (the exact chord
  integral), read at the strip's middle; 3-D: square cells of at most ``spacing`` on
  the face, each weighted by the disk's area in it (8 x 8 sub-cells), read at the
  cell's centre. A pressure linear along the wall averages to its value at the
  centre."""
  c = np.asarray(point, float)
  tangents = [i for i in range(c.size) if i != axis]
  r = diameter / 2.0
  m = max(2, int(np.ceil(diameter / spacing - 1e-9)))
  edges = np.linspace(-1.0, 1.0, m + 1)
  mids = 0.5 * (edges[:-1] + edges[1:])
  if len(tangents) == 1:
    area = lambda s: 0.5 * (s * np.sqrt(1.0 - s * s) + np.arcsin(s))   # int sqrt(1 - s^2)
    w = np.diff(area(edges))
    offs = [mids[:, None]]
  else:
    sub = (np.arange(8) + 0.5) / 8.0
    lo = edges[:-1, None] + (edges[1] - edges[0]) * sub[None, :]       # [m, 8]
    a, b = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
    su = lo[a.ravel()][:, :, None] ** 2 + lo[b.ravel()][:, None, :] ** 2   # [m^2, 8, 8]
    w = np.mean(su <= 1.0, axis=(1, 2))
    offs = [mids[a.ravel()][:, None], mids[b.ravel()][:, None]]
  keep = w > 0
  points = np.repeat(c[None, :], int(keep.sum()), axis=0)
  for t, o in zip(tangents, offs):
    points[:, t] += r * o[keep, 0]
  return points, w[keep] / w[keep].sum()


def _ambient(state, physics: Physics, ambient_point):
  """The pressure a gauge reading is taken against (pressure_probe's doc)."""
  if ambient_point is not None and physics.two_phase:
    return interpolated_pressure(state, jnp.asarray(ambient_point, state.position.dtype),
                                 physics, phase=AIR)
  return physics.p_background


def _gauge(state, pt, ref, physics: Physics, extrapolate: bool, clip_negative: bool):
  """The gauge pressure at one point ``pt`` against ``ref`` (pressure_probe); 0 where no
  fluid particle is within 2 h of the point (a dry sensor)."""
  floor = ref if clip_negative else None      # gauge pressure of each particle >= 0
  p = _by_wetting_phase(state, pt, physics, lambda phase: interpolated_pressure(
      state, pt, physics, phase, extrapolate, floor, ref), ref)
  return p - ref


def velocity_probe(point, axis: int, physics: Physics):
  """fn(state) -> the fluid velocity's component ``axis`` [m/s] at ``point`` (module
  doc): the gauge reads the phase that wets it, as ``pressure_probe`` does."""
  point = jnp.asarray(point)

  def fn(state):
    pt = point.astype(state.position.dtype)
    return _by_wetting_phase(state, pt, physics, lambda phase: _shepard(
        state, pt, physics, phase, state.velocity[:, axis], 0.0))

  return fn


def patch_points(start, end, spacing: float):
  """The sample points of a patch on a tank face and the area (2-D: length) each stands
  for: the patch's cells of at most ``spacing`` along each axis of the face, their
  midpoints. start, end [d]: the patch's ends (2-D) or opposite corners (3-D); the face
  is the axis along which they agree. Returns (points [M, d], dA [], normal axis)."""
  start, end = np.asarray(start, float), np.asarray(end, float)
  flat = np.flatnonzero(np.abs(end - start) <= 1e-12 * max(1.0, np.abs(start).max()))
  if flat.size != 1:
    raise ValueError(f"a patch from {start.tolist()} to {end.tolist()} must be flat along "
                     f"exactly one axis (its face's), not {flat.size}")
  axis = int(flat[0])
  grids, dA = [], 1.0
  for i in range(start.size):
    if i == axis:
      grids.append(np.array([start[i]]))
      continue
    lo, hi = sorted((start[i], end[i]))
    m = max(1, int(np.ceil((hi - lo) / spacing - 1e-9)))
    grids.append(lo + (np.arange(m) + 0.5) * (hi - lo) / m)
    dA *= (hi - lo) / m
  points = np.stack(np.meshgrid(*grids, indexing="ij"), -1).reshape(-1, start.size)
  return points, dA, axis


def force_probe(start, end, spacing: float, physics: Physics, ambient_point=None,
                clip_negative: bool = True, batch: int = 32):
  """fn(state) -> the force [N per metre of depth in 2-D, N in 3-D] that the fluid's
  gauge pressure exerts on a patch of a tank wall: the "extrapolated" wall-sensor reading
  of ``pressure_probe`` integrated over the patch (``patch_points``: the midpoint rule on
  cells of at most ``spacing``), positive where the fluid pushes the wall outwards. Over
  the whole wet height of a tank at rest it is rho g H^2 / 2 per metre (2-D). The points
  are read ``batch`` at a time (memory [batch, N])."""
  points, dA, _ = patch_points(start, end, spacing)
  pts = jnp.asarray(points)

  def fn(state):
    ref = _ambient(state, physics, ambient_point)
    one = lambda pt: _gauge(state, pt, ref, physics, True, clip_negative)
    p = jax.lax.map(one, pts.astype(state.position.dtype), batch_size=batch)
    return jnp.sum(p) * dA

  return fn


def ambient_point(tank, physics: Physics):
  """Default ambient reference: mid-length, 2 h below the lid."""
  tank = np.asarray(tank, float)
  pt = tank / 2.0
  pt[-1] = tank[-1] - 2.0 * physics.h
  return pt


WALL_SHARE_MAX = 0.9    # of the kernel in walls: 3/4 on a 2-D tank's corner, 7/8 on a
                        # 3-D one's (a point in the tank is never deeper in the walls)


def water_fraction(state, points, physics: Physics):
  """phi at each of ``points`` [M, d] (see module doc)."""
  def one(pt):
    fluid = state.kind == FLUID
    water = fluid & (state.phase == WATER)
    w = _weights(state, pt, physics, True)          # V W of every particle, walls too
    ww = jnp.sum(jnp.where(water, w, 0.0))
    # the filling of the kernel's part outside the walls: beside a wall the water fills
    # only the part on its side (single-phase, 1/2 in still water at the wall's face,
    # where a gauge read 0 and one dp from it 9 % low before 2026-12-25)
    walls = jnp.minimum(jnp.sum(jnp.where(state.kind == BOUNDARY, w, 0.0)), WALL_SHARE_MAX)
    filling = ww / (1.0 - walls)
    if physics.two_phase:
      phi = ww / jnp.maximum(jnp.sum(jnp.where(fluid, w, 0.0)), 1e-12)
      # where the particles (walls too, not the excluded) fill less than half the kernel
      # there is empty space, above an air that fills the tank only to scene.air_top:
      # the filling, as single-phase (a jet there would otherwise wet its whole support)
      filled = jnp.sum(jnp.where(state.kind != EXCLUDED, w, 0.0))
      return jnp.where(filled >= 0.5, phi, filling)
    return filling
  return jax.vmap(one)(points)


def level_probe(x: float, height: float, dp: float, physics: Physics, lateral=None):
  """fn(state) -> water level [m] at horizontal position x (2-D) or (x, lateral) (3-D):
  the wetted length of the vertical line, as a wire wave gauge reads it (samples every
  dp/4, ``wetted_length``). Under a plain column it is the surface height; a
  jet or spray passing above the gauge adds only its own thickness, not the air gap below
  it (the highest wet point read 0.74 m where Zhou's H1 gauge read 0.27 m as the
  returning jet crossed it, dp = 0.01, t = 1.4 s)."""
  step = dp / 4.0
  ys = np.arange(0.5 * step, height, step)
  cols = [np.full_like(ys, x)]
  if physics.dim == 3:
    if lateral is None:           # no default: y = 0 is the side wall (config: mid-tank)
      raise ValueError("a 3-D level gauge needs its lateral position y (lateral)")
    cols.append(np.full_like(ys, lateral))
  pts = np.stack(cols + [ys], axis=-1)

  def fn(state):
    phi = water_fraction(state, jnp.asarray(pts, state.position.dtype), physics)
    return wetted_length(phi, step)

  return fn


def _wet_fraction(a, b):
  """The part of the stretch from a to b (phi at its ends, phi linear along it) where
  phi >= 1/2."""
  wa, wb = a >= 0.5, b >= 0.5
  mixed = wa != wb
  cross = (jnp.maximum(a, b) - 0.5) / jnp.where(mixed, jnp.abs(a - b), 1.0)
  return jnp.where(mixed, cross, wa.astype(a.dtype))


def wetted_length(phi, step):
  """The length of a line along which phi (samples every ``step``, the first step / 2 from
  its start) is at least 1/2, phi taken linear between samples and, over the half-steps
  at the two ends, extrapolated from the two samples beside them: each stretch counts
  the part of it above 1/2. Where no sample lies within one step of a crossing of 1/2 it
  is the count of wet samples times step; at a crossing it is the crossing's linear
  interpolation, so the reading moves continuously with the water and has a gradient
  (the count's is zero: a level could not be fitted by gradient before 2026-12-24)."""
  if phi.shape[0] < 2:
    return (phi[0] >= 0.5).astype(phi.dtype) * jnp.asarray(step, phi.dtype)
  inner = jnp.sum(_wet_fraction(phi[:-1], phi[1:]))
  first = phi[0] - 0.5 * (phi[1] - phi[0])          # phi at the line's ends, linear
  last = phi[-1] + 0.5 * (phi[-1] - phi[-2])
  ends = 0.5 * (_wet_fraction(first, phi[0]) + _wet_fraction(phi[-1], last))
  return (inner + ends) * jnp.asarray(step, phi.dtype)


def maxz_probe(foot, height: float, distlimit: float, up: int = -1):
  """fn(state) -> the height [m] of the highest water particle within ``distlimit`` [m]
  of the vertical line from ``foot`` [d] up to ``height`` [m] above it, the foot's
  height where there is none (module doc). ``up``: the vertical axis."""
  foot = np.asarray(foot, float)
  up = up % foot.size
  lateral = [i for i in range(foot.size) if i != up]
  z0, z1 = float(foot[up]), float(foot[up] + height)

  def fn(state):
    water = (state.kind == FLUID) & (state.phase == WATER)
    x = state.position
    r2 = sum((x[:, i] - foot[i]) ** 2 for i in lateral)
    z = x[:, up]
    near = water & (r2 <= distlimit ** 2) & (z >= z0) & (z <= z1)
    top = jnp.max(jnp.where(near, z, -jnp.inf))
    return jnp.where(jnp.any(near), top, jnp.asarray(z0, z.dtype))

  return fn


def front_probe(length: float, dp: float, min_particles: int = 3):
  """fn(state) -> leading edge x [m] of the water body (see module doc)."""
  width = 2.0 * dp
  nbins = int(np.ceil(length / width)) + 1

  def fn(state):
    water = (state.kind == FLUID) & (state.phase == WATER)
    x = state.position[:, 0]
    b = jnp.clip(jnp.floor(x / width).astype(jnp.int32), 0, nbins - 1)
    count = jax.ops.segment_sum(water.astype(jnp.int32), b, num_segments=nbins)
    occupied = count >= min_particles
    first = jnp.argmax(occupied)
    after = jnp.arange(nbins) >= first
    run = jnp.cumprod(jnp.where(after, occupied, True).astype(jnp.int32))
    last = jnp.sum(run) - 1
    edge = jnp.max(jnp.where(water & (b == last), x, -jnp.inf))
    return jnp.where(jnp.any(occupied), edge, 0.0)

  return fn


def on_built_wall(point, tank, built):
  """A point that lies on a face of the tank as the scene gives it, moved onto that face
  as the lattice builds it (scene.built_tank): a sensor on the wall stays on the wall
  (Zhou at dp = 0.03: P at x = 3.22 m reads at 3.21 m, where the wall is built, not
  1 cm inside it). Other coordinates are kept."""
  p = np.asarray(point, float).copy()
  for i, side in faces_of(p, tank):
    if side != 0.0:
      p[i] = built[i]
  return p


def force_patch(scene, p) -> tuple[np.ndarray, np.ndarray]:
  """A force probe's (start, end) on the tank as built: the face it lies on (the axis
  along which both ends are within the config's tolerance of 0 or of the tank's size)
  set exactly onto the built wall in both ends, and the patch cut to the built tank (a
  patch reaching beyond it would read inside the wall layers). scene: spec.Scene; p:
  spec.ForceProbe."""
  tank = np.asarray(scene.tank, float)
  built = built_tank(tank, scene.dp)
  start, end = np.array(p.start, float), np.array(p.end, float)
  for i, side in set(faces_of(start, tank)) & set(faces_of(end, tank)):
    start[i] = end[i] = 0.0 if side == 0.0 else built[i]
  return np.clip(start, 0.0, built), np.clip(end, 0.0, built)


def from_config(cfg: RunSpec | dict, physics: Physics) -> dict:
  """The probes of a scene (a RunSpec, or a config dict: validated): name -> fn(state),
  on the tank as it is built."""
  spec = spec_of(cfg)
  sc, pr = spec.scene, spec.probes
  tank = np.asarray(sc.tank, float)
  built = built_tank(tank, sc.dp)
  out = {}
  # the air's pressure below the lid; an air with a free surface (scene.air_top) is at
  # zero gauge pressure there, the ambient of single-phase (physics.p_background)
  amb = ambient_point(built, physics) if sc.air and sc.air_top is None else None
  for p in pr.pressure:
    pt = on_built_wall(p.point, tank, built)
    face = None
    if p.diameter > 0:
      axis = faces_of(p.point, tank)[0][0]
      face = sensor_face(pt, axis, p.diameter, sc.dp / 2)
    if p.method != "extrapolated":
      pt = wall_offset_point(pt, built, physics.h)
      if face is not None:
        face = (np.stack([wall_offset_point(q, built, physics.h) for q in face[0]]), face[1])
    out[p.name] = pressure_probe(pt, physics, amb, p.method, p.clip_negative, face)
  for p in pr.level:
    out[p.name] = level_probe(p.x, built[-1], sc.dp, physics, p.y)
  for p in pr.maxz:
    foot = on_built_wall(p.point, tank, built)
    height = built[sc.up] - foot[sc.up] if p.height is None else p.height
    out[p.name] = maxz_probe(foot, height, 2.0 * sc.dp if p.distlimit is None
                             else p.distlimit, sc.up)
  for p in pr.front:
    out[p.name] = front_probe(built[0], sc.dp, p.min_particles)
  for p in pr.velocity:
    for axis, column in enumerate(velocity_columns(p.name, sc.dim)):
      out[column] = velocity_probe(p.point, axis, physics)
  for p in pr.force:
    # on the tank as built: the face moved onto the built wall, the patch cut to the
    # built tank (a patch reaching beyond it would read inside the wall layers)
    start, end = force_patch(sc, p)
    try:
      out[p.name] = force_probe(start, end, p.spacing or sc.dp / 2, physics, amb,
                                p.clip_negative)
    except ValueError:
      raise ConfigError(f"probes.force[{p.name}]",
                        f"the patch from {list(p.start)} to {list(p.end)} is empty on the tank "
                        f"as built ({[round(float(b), 12) for b in built]} m at dp = "
                        f"{sc.dp:g}): make it longer") from None
  return out
