"""Wall models: how a fluid particle meets the wall particles.

Walls are ``scene.boundary_layers`` layers of fixed particles outside the tank. What a
fluid-wall pair computes depends on ``walls.model``:

dbc     DualSPHysics' dynamic boundary particles (Crespo et al. 2007): a wall particle is
        a fluid particle that does not move. Its density evolves by eq. 3 from the fluid
        of both phases, its pressure is the water EOS of that density (floored at rho0),
        and the pair is evaluated as any other. The wall repels by the pressure it builds
        up, which opens a gap of about 1.5 h between fluid and wall, and an air particle
        beside it feels the water-stiff wall pressure divided by its own density.
mirror  the generalised wall of Adami, Hu & Adams (2012), evaluated per neighbour (as
        SPHinXsys does): fluid particle a sees each wall particle w as a copy of itself
        at w's position, with w's velocity (0; a block of scene.moving its own), with
        a's density, phase and sound speed, and with
        a's pressure carried to w hydrostatically:
            p_w = p_a + rho_a (g - a_w) . (x_w - x_a)    (Adami et al. 2012, eq. 27)
        (a_w the wall's acceleration: 0 but on a sinusoidal block of scene.moving,
        physics/motion.py)
        and the wall's volume V_w = m_w / rho_w (= dp^d: a mirror wall's density stays
        at the water's rho0). So each phase meets the wall as
        itself (air as air, water as water), with no gap: the wall layers complete the
        kernel support with the pressure the fluid has. A wall particle's own density is
        not used and does not evolve; its reported pressure is p_background.
adami   the generalised wall of Adami, Hu & Adams (2012) as they wrote it (and as
        TrixiParticles' AdamiPressureExtrapolation evaluates it): each wall particle w
        takes one pressure per phase, the Shepard average of the fluid of that phase
        around it carried to w hydrostatically,
            p_w = sum_f [p_f + rho_f (g - a_w) . (x_w - x_f)] W_wf / sum_f W_wf   (eq. 27)
        and a fluid particle meets w with the p_w of its own phase (with the mirror
        pressure above where w has no fluid of that phase within 2 h), and otherwise as
        under mirror (a's density, sound speed, EOS, w's velocity, volume V_w). The
        wall pressure is then a smooth field along the wall, shared by the fluid
        particles beside it, where mirror lets each particle see its own.
mdbc    modified dynamic boundary particles (English et al. 2021; DualSPHysics'
        Boundary = 2 with SlipMode "DBC vel = 0"), single-phase: each wall particle w has
        a ghost node g_w, its mirror image across the tank's inner faces
        (``ghost_nodes``; at a corner across both faces), and takes the density of the
        fluid around g_w extrapolated to w to first order:
            [rho_g, grad rho_g] = A^-1 [sum_f m_f W_gf, sum_f m_f grad_g W_gf],
            A = sum_f V_f [[W_gf, (x_f - x_g) W_gf], [grad_g W_gf, (x_f - x_g) grad_g W_gf]]
            rho_w = max(rho_g + (x_w - x_g) . grad rho_g, rho0)
        ``mdbc_density``. Where A is not fit to invert (DualSPHysics v5.4's tests: the
        ghost's kernel sum sum_f V_f W_gf under 0.1, det A under 1e-3, or the condition
        number dp^2 |A|_inf |A^-1|_inf over 50) rho_w is Shepard's density at g_w,
        sum_f m_f W / sum_f V_f W; rho0 where no fluid is within 2 h of g_w. The floor
        at rho0 is the one DualSPHysics puts on every boundary density it updates (and
        this code's dbc walls: a wall pushes, never pulls); measured without it, the
        front of a small dam break went 0.52 dp past the impact wall's surface at dp
        0.02 against 0.09 dp with it (tests/test_walls.py). A fluid particle meets w as
        a dynamic boundary particle at rest: density rho_w, pressure the water EOS of it,
        mass rho0 V_w, the fluid's sound speed; continuity takes u_w = 0 and eq. 4's
        diffusion is off for the pair. The ghost nodes need neighbours of their own: the
        list holds a row for each (NeighbourSearch.ghosts, ``api.make_search``).
        Two-phase scenes are refused: with either phase's own density at the ghost, or
        with the pressure of both, a dam break's water front was drawn into the floor
        (to 0.98 dp below its surface; the front's water in tension meets a wall that
        does not follow it) or the air went past the first wall layer (docs/model.md).

``walls.slip`` chooses whether the artificial viscosity acts between fluid and wall
(``slip``). Every model keeps the wall's normal velocity zero through eq. 3.

``walls.confine`` ("none", "air" or "all") adds a kinematic bound to any model, as
SPHinXsys' static-confinement bounding does (ShapeSurfaceBounding: a particle nearer
the surface than half a spacing is put back at half a spacing): after each step a
fluid particle of the chosen phase that lies nearer a face of the tank than dp / 2 (the
lattice's distance at rest) is put back at dp / 2, and the component of its velocity
into that wall (of both the new velocity and the one the leapfrog keeps) is removed,
an inelastic contact. Under the kick-drift the bound acts on the kick instead
(``bound_kick``): the velocity into a face is limited to the one that ends the drift on
the bound, (x_bound - x) / dt, so the particle arrives on it and stops there; unlike the
clamp, whose velocity jumps between a particle just short of the bound and one just
past it, the limit is continuous in the state, and a differentiated rollout
(``python -m sph2p_jax.calibrate``) gets the gradient central differences give. The wall models repel a particle only by pressure: a soft air
(c_air = c_water) moving at a tenth of its sound speed or more, or one below ambient
pressure, is pulled into the wall layers where it meets its own pressure on every side
and runs along them out of the tank (docs/validation.md, "A wall bound for the soft
air"). The bound is the tank's inner faces (``scene.tank`` as built, the top
only with a lid): the walls of every scene.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sph2p_jax.physics import choices, kernel
from sph2p_jax.physics.eos import tait_pressure
from sph2p_jax.physics.state import fluid_of
from sph2p_jax.numerics import neighbours, reductions

MODELS = choices.WALL_MODELS
SLIPS = choices.WALL_SLIPS
CONFINE = choices.WALL_CONFINE


def confine_bounds(tank, dp: float, lid: bool, dim: int) -> tuple[tuple, tuple]:
  """(lo, hi) [d] m of ``walls.confine``: the inner faces of the tank as built
  (scene.built_tank: [0, tank]) moved dp / 2 inwards; hi is +inf upwards without a lid."""
  if tank is None or len(tank) != dim:
    raise ValueError(f"walls.confine needs the tank's {dim} inner sizes, got {tank!r}")
  lo = tuple(0.5 * float(dp) for _ in range(dim))
  hi = tuple(float(t) - 0.5 * float(dp) for t in tank)
  if not lid:
    hi = hi[:-1] + (float("inf"),)
  if any(h <= l for l, h in zip(lo, hi)):
    raise ValueError(f"walls.confine: the tank {tuple(tank)} is under one spacing dp = "
                     f"{dp} across")
  return lo, hi


def bound(state, new, physics):
  """(new, n): the state ``new`` after a step from ``state`` (its kind and phase choose
  the particles) with the bound of ``walls.confine`` applied (module doc), and n [] int32
  the particles it put back; unchanged, and 0, with "none". Under Verlet and Symplectic
  a particle beyond the bound is put back on it and the velocity into the face removed
  from both velocity levels; under the kick-drift, whose drift bound_kick has already
  limited, only the positions are put back (the shift's part beyond the bound, or
  rounding), which keeps the step continuous in the state."""
  if physics.confine == "none":
    return new, jnp.asarray(0, jnp.int32)
  if physics.scheme == "kick_drift":
    # bound_kick has limited the drift: only the shift (or rounding) ends a particle
    # beyond the bound, and it is put back there, its velocity left (continuous)
    chosen, lo, hi = _chosen_and_bounds(state, physics, new.position.dtype)
    position = jnp.where(chosen, jnp.clip(new.position, lo, hi), new.position)
    n = jnp.sum(jnp.any(position != new.position, axis=1), dtype=jnp.int32)
    return new.replace(position=position), n
  position, velocity, velocity_prev, n = _confined(state, new.position, new.velocity,
                                                   new.velocity_prev, physics)
  return new.replace(position=position, velocity=velocity,
                     velocity_prev=velocity_prev), n


def bound_kick(state, velocity, dt, physics):
  """The kick-drift's kicked velocity [N, d] limited, for the particles of
  ``walls.confine``, so that the drift state.position + dt velocity ends on the bound and
  not beyond it: the component into a face becomes (bound - x) / dt where the kick would
  carry the particle past it (zero for a particle already on the bound). The density
  (eq. 3 of the kick) and the drift then use the velocity the bound leaves, as under
  Verlet, whose density follows the velocity of t^n after the bound; and the limit is
  continuous in the state (a particle just short of the bound and one just past it are
  limited alike), so a differentiated rollout sees no jump (unchanged with "none").
  Returns (velocity, n), n [] int32 the particles whose kick it limited."""
  if physics.confine == "none":
    return velocity, jnp.asarray(0, jnp.int32)
  chosen, lo, hi = _chosen_and_bounds(state, physics, velocity.dtype)
  x = state.position
  # the fastest velocity into each face that keeps the drift inside (0 for a particle
  # on or beyond the face; no limit for a step of dt = 0, which does not drift)
  moves = dt > 0
  inv_dt = jnp.where(moves, 1.0 / jnp.where(moves, dt, 1.0), 0.0)
  v_lo = jnp.where(moves, (jnp.minimum(lo, x) - x) * inv_dt, -jnp.inf)
  v_hi = jnp.where(moves, (jnp.maximum(hi, x) - x) * inv_dt, jnp.inf)
  limited = jnp.where(chosen, jnp.clip(velocity, v_lo, v_hi), velocity)
  n = jnp.sum(jnp.any(limited != velocity, axis=1), dtype=jnp.int32)
  return limited, n


def _chosen_and_bounds(state, physics, dtype):
  """The particles walls.confine bounds [N, 1] bool and its faces lo, hi [d] (dtype)."""
  return (fluid_of(state, physics.confine)[:, None],
          jnp.asarray(physics.confine_lo, dtype), jnp.asarray(physics.confine_hi, dtype))


def _confined(state, position, velocity, velocity_prev, physics):
  """bound's clamp (physics.confine other than "none"): position, both velocities, n."""
  chosen, lo, hi = _chosen_and_bounds(state, physics, position.dtype)
  below = chosen & (position < lo)
  above = chosen & (position > hi)

  def no_inflow(v):
    return jnp.where(below, jnp.maximum(v, 0.0), jnp.where(above, jnp.minimum(v, 0.0), v))

  position = jnp.where(below, lo, jnp.where(above, hi, position))
  n = jnp.sum(jnp.any(below | above, axis=1), dtype=jnp.int32)
  return position, no_inflow(velocity), no_inflow(velocity_prev), n


def slip(viscous_term, fluid_pair, physics):
  """The viscous term of each pair under ``walls.slip``: "no_slip" keeps it for
  fluid-wall pairs (the wall drags the fluid towards its own velocity, 0 unless it
  moves, as DualSPHysics does); "free_slip" drops it there (no shear stress at the
  wall, as the ghost walls of Marrone et al. 2011)."""
  if physics.wall_slip == "no_slip":
    return viscous_term
  return jnp.where(fluid_pair, viscous_term, 0.0)


SHEPARD_MIN = 1e-6      # of the kernel's peak value: below it a Shepard sum is empty
MDBC_SINGLE_PHASE = ("walls.model = \"mdbc\" is single-phase (a dam break's two-phase "
                     "front is drawn into its walls, docs/model.md): set walls.model = "
                     "\"adami\" for a scene with air")
# mdbc's choice between the first-order density and Shepard's, DualSPHysics' (v5.4,
# JSphCpu_mdbc.cpp): first order where the ghost's kernel sum is at least 0.1, det A at
# least 1e-3 and the condition number dp^2 |A|_inf |A^-1|_inf at most 50, Shepard's
# otherwise; either floored at rho0
MDBC_KERNEL_SUM_MIN = 0.1
MDBC_DET_MIN = 1e-3
MDBC_COND_MAX = 50.0


def shepard(num, den, den_min):
  """(num / den, has) of a Shepard sum: where den is at most den_min the sum counts as
  empty (has False, value 0). den's denominator is replaced before the division, not
  clipped, so that d(num/den)/d den = -num/den^2 stays finite in float32 (a den of
  1e-20 made the gradient of a whole rollout NaN)."""
  has = den > den_min
  return jnp.where(has, num / jnp.where(has, den, 1.0), 0.0), has


def empty_below(physics):
  """A W-sum's den_min for ``shepard``: SHEPARD_MIN of the kernel's peak value (one
  particle at the edge of the support, q > 1.97, weighs less)."""
  return SHEPARD_MIN * kernel.value(jnp.zeros(()), physics.h, physics.dim)


def wall_faces(tank, lid: bool, dim: int) -> tuple:
  """The tank's inner sizes as built [d] m (+inf above an open top): mdbc's ghost nodes
  mirror across the faces x = 0 and x = wall_faces on each axis."""
  if tank is None or len(tank) != dim:
    raise ValueError(f"walls.model = \"mdbc\" needs the tank's {dim} inner sizes, got "
                     f"{tank!r}")
  faces = tuple(float(t) for t in tank)
  return faces if lid else faces[:-1] + (float("inf"),)


def ghost_nodes(position, faces):
  """mdbc's ghost node of each wall particle [W, d]: its mirror image across each inner
  face of the tank it lies beyond (position [W, d] m; NumPy or jax arrays; faces:
  ``wall_faces``). A wall particle off a corner is mirrored across both faces (a point
  reflection through the corner, as DualSPHysics' normals point at a corner)."""
  xp = np if isinstance(position, np.ndarray) else jnp
  hi = xp.asarray(faces, position.dtype)
  return xp.where(position < 0.0, -position,
                  xp.where(position > hi, 2.0 * hi - position, position))


def _det(A):
  """det of [W, k, k] matrices: the 3 x 3 ones (2-D) by the rule of Sarrus, elementwise
  (XLA's batched LU on the CPU cost 1.9 ms a step for 1,000 of them), others by LU."""
  if A.shape[-1] != 3:
    return jnp.linalg.det(A)
  a = lambda i, j: A[:, i, j]
  return (a(0, 0) * (a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1))
          - a(0, 1) * (a(1, 0) * a(2, 2) - a(1, 2) * a(2, 0))
          + a(0, 2) * (a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0)))


def _inverse(A):
  """The inverse of [W, k, k] invertible matrices: 3 x 3 by the adjugate, elementwise;
  others by jnp.linalg.inv."""
  if A.shape[-1] != 3:
    return jnp.linalg.inv(A)
  a = lambda i, j: A[:, i, j]
  cof = lambda i, j: (a((i + 1) % 3, (j + 1) % 3) * a((i + 2) % 3, (j + 2) % 3)
                      - a((i + 1) % 3, (j + 2) % 3) * a((i + 2) % 3, (j + 1) % 3))
  adj = jnp.stack([jnp.stack([cof(j, i) for j in range(3)], axis=-1) for i in range(3)],
                  axis=-2)                                # adj[i, j] = cofactor(j, i)
  return adj / _det(A)[:, None, None]


def mdbc_density(per: dict, pairs, physics, n: int, walls_from: int) -> dict:
  """Each wall particle's mdbc density and pressure ([N], used on wall rows):
  {"rho_wall", "p_wall", "has_wall"} (module doc; single-phase). "has_wall" is True on
  the wall rows: the mdbc wall is defined wherever there is a wall.

  per: rhs._per_particle's fields; pairs: the dense list [N + W, K] whose rows N .. are
  the ghost nodes' (NeighbourSearch.ghosts), one per wall particle walls_from .. N - 1.
  """
  walls = slice(walls_from, n)
  x_w = jnp.stack([c[walls] for c in per["x"]], axis=1)
  x_g = ghost_nodes(x_w, physics.wall_faces)
  ghost_rows = pairs[n:]
  valid = ghost_rows < n
  bi = jnp.where(valid, ghost_rows, 0)
  r = [c[bi] - x_g[:, i, None] for i, c in enumerate(per["x"])]     # x_f - x_g
  r2 = sum(ri * ri for ri in r)
  near = (valid & ~per["bd"][bi] & (r2 < (kernel.SUPPORT * physics.h) ** 2)).astype(r2.dtype)
  w = kernel.value(kernel.safe_sqrt(r2), physics.h, physics.dim)
  grad = [-kernel.gradient_factor(r2, physics.h, physics.dim) * ri for ri in r]   # grad_g W
  vol = per["vol"][bi] * near
  d = physics.dim
  eye = jnp.eye(d + 1, dtype=x_w.dtype)
  dx = x_w - x_g                                                    # x_w - x_g [W, d]
  inf_norm = lambda M: jnp.max(jnp.sum(jnp.abs(M), axis=-1), axis=-1)
  rows = [w] + grad                                     # W and grad_g W, per neighbour
  mass = per["m"][bi] * near                            # m_f, where the fluid is
  # A's entries, then the right-hand side's, in one fused pass over the ghosts' rows
  terms = [vol * f * c for f in rows for c in [1.0] + r] + [mass * f for f in rows]
  sums, _ = reductions.row_sums_and_max(tuple(terms), jnp.zeros_like(r2))
  k = d + 1
  A = jnp.stack(sums[:k * k], axis=-1).reshape(-1, k, k)  # [W, d + 1, d + 1]
  m_sums = jnp.stack(sums[k * k:], axis=-1)              # [W, d + 1]
  kernel_sum = A[:, 0, 0]                               # sum_f V_f W_gf
  det = jax.lax.stop_gradient(_det(A))
  invertible = (kernel_sum >= MDBC_KERNEL_SUM_MIN) & (jnp.abs(det) >= MDBC_DET_MIN)
  A_safe = jnp.where(invertible[:, None, None], A, eye)
  A_inv = _inverse(A_safe)
  cond = jax.lax.stop_gradient(physics.dp ** 2 * inf_norm(A_safe) * inf_norm(A_inv))
  first = invertible & (cond <= MDBC_COND_MAX)
  u = jnp.einsum("wij,wj->wi", A_inv, m_sums)            # [rho_g, grad rho_g]
  # Shepard's density at the ghost; a V W sum, so its empty bound is a W-sum's times V
  rho_shepard, has = shepard(m_sums[:, 0], kernel_sum,
                             empty_below(physics) * physics.dp ** physics.dim)
  rho0 = physics.rho0_water
  # to first order through the ghost where A allows it, else Shepard's density at the
  # ghost (rho0 where no fluid weighs in within 2 h of it); never below rho0
  rho = jnp.maximum(jnp.where(first, u[:, 0] + jnp.sum(dx * u[:, 1:], axis=1),
                              jnp.where(has, rho_shepard, rho0)), rho0)
  into = lambda v: neighbours.rows_into(v, walls, n)
  return {"rho_wall": into(rho), "has_wall": into(jnp.ones(n - walls_from, bool)),
          "p_wall": into(tait_pressure(rho, physics.rho0_water, physics.B,
                                       physics.gamma_water, physics.p_background))}


def adami_pressure(per: dict, pairs, physics, layout: str, n: int,
                   rows: slice | None = None) -> dict:
  """Each particle's Adami wall pressure per phase (used on wall particles only):
  {"p_wall": [N] Pa, "has_wall": [N] bool} from the water and, two-phase, also
  "p_wall_air", "has_wall_air" from the air (eq. 27 above, W-weighted Shepard sums over
  the fluid neighbours within 2 h).

  per: the per-particle fields of rhs._per_particle; pairs and layout as rhs.rhs;
  rows (dense): the wall rows, where a list has them together (the sums are 0 on
  fluid rows).
  """
  def sums(W: dict, F: dict, valid):
    """(num, den) that fluid side F adds to wall side W, per phase."""
    r2 = sum((xw - xf) ** 2 for xw, xf in zip(W["x"], F["x"]))
    w = kernel.value(kernel.safe_sqrt(r2), physics.h, physics.dim)
    w = w * (valid & W["bd"] & ~F["bd"] & (r2 < (kernel.SUPPORT * physics.h) ** 2))
    g_dot = sum(physics.gravity[i] * (xw - xf)
                for i, (xw, xf) in enumerate(zip(W["x"], F["x"])))
    if "aw" in W:                  # (g - a_w) . (x_w - x_f): an accelerating wall
      g_dot = g_dot - sum(a * (xw - xf) for a, xw, xf in zip(W["aw"], W["x"], F["x"]))
    pw = F["p"] + F["rho"] * g_dot
    phases = [~F["air"], F["air"]] if physics.two_phase else [True]
    out = []
    for ph in phases:
      wp = jnp.where(ph, w, 0.0)
      out += [wp * pw, wp]
    return out

  tot = neighbours.reduce_pairs(per, pairs, layout, n, sums, rows=rows)

  # where the fluid of a phase weighs less than SHEPARD_MIN of the peak the wall has
  # none of it (``shepard``): the mirror pressure is used
  den_min = empty_below(physics)
  out = dict(zip(("p_wall", "has_wall"), shepard(tot[0], tot[1], den_min)))
  if physics.two_phase:
    out.update(zip(("p_wall_air", "has_wall_air"), shepard(tot[2], tot[3], den_min)))
  return out


def mirror_pressure(p_fluid, rho_fluid, g_dot_r):
  """p_w = p_a + rho_a g . (x_w - x_a) [Pa], with g_dot_r = g . (x_a - x_w)."""
  return p_fluid - rho_fluid * g_dot_r


def seen_by_fluid(A: dict, B: dict, g_dot_r, physics) -> tuple[dict, dict]:
  """The pair's two sides with each wall side replaced by what the fluid side sees.

  A and B map field names to per-particle values of the two sides (``rhs._per_particle``:
  x, v, rho, inv_rho, vol, m, p, c0, rho0, gamma, bd, air); g_dot_r = g . (x_a - x_b).
  With the dbc model nothing changes. With the mirror model, where b is a wall and a is
  fluid, b takes a's density, 1/rho, phase, sound speed and EOS constants (keeping its own
  velocity: 0, or a moving block's),
  the mass rho_a V_w and the pressure of ``mirror_pressure``; and the same with a and b
  exchanged. Positions and the boundary flags stay, so eq. 4's diffusion stays off and
  the wall side receives no rate that is used.
  """
  if physics.wall_model == "dbc":
    return A, B
  wall_b = B["bd"] & ~A["bd"]
  wall_a = A["bd"] & ~B["bd"]
  moving = bool(physics.moving)
  g_a = g_b = g_dot_r
  if "aw" in A:                      # (g - a_w) . r for the wall side that accelerates
    r = tuple(xa - xb for xa, xb in zip(A["x"], B["x"]))
    g_a = g_dot_r - sum(a * ri for a, ri in zip(A["aw"], r))
    g_b = g_dot_r - sum(a * ri for a, ri in zip(B["aw"], r))
  return (_mirror(A, B, wall_a, -g_a, moving), _mirror(B, A, wall_b, g_b, moving))


def _wall_pressure(wall: dict, fluid: dict, g_dot_r):
  """The pressure the fluid side meets at the wall side: the mirror pressure, or under
  adami (where ``wall`` carries "p_wall") the wall's pressure for the fluid's phase."""
  p = mirror_pressure(fluid["p"], fluid["rho"], g_dot_r)
  if "p_wall" not in wall:
    return p
  if "p_wall_air" in wall:
    p_w = jnp.where(fluid["air"], wall["p_wall_air"], wall["p_wall"])
    has = jnp.where(fluid["air"], wall["has_wall_air"], wall["has_wall"])
  else:
    p_w, has = wall["p_wall"], wall["has_wall"]
  return jnp.where(has, p_w, p)


def _mirror(wall: dict, fluid: dict, where, g_dot_r, moving: bool = False) -> dict:
  """``wall``'s fields replaced, where ``where``, by the mirror of ``fluid`` (under mdbc,
  where ``wall`` carries "rho_wall", with the wall's own density and mass rho0 V_w).

  g_dot_r = g . (x_fluid - x_wall). The wall keeps its own velocity: with ``moving``
  (a scene with scene.moving) as it is, else the literal 0 of a fixed wall (the same
  value, and the program of the scenes without moving walls as before, to the bit)."""
  pick = lambda mirrored, own: jnp.where(where, mirrored, own)
  vol = wall["vol"]
  if "rho_wall" in wall:             # mdbc: a boundary particle at its own density
    rho, inv_rho, m = wall["rho_wall"], 1.0 / wall["rho_wall"], fluid["rho0"] * vol
  else:                              # mirror, adami: the fluid's density
    rho, inv_rho, m = fluid["rho"], fluid["inv_rho"], fluid["rho"] * vol
  return {
      **wall,
      "v": wall["v"] if moving else tuple(pick(0.0, vw) for vw in wall["v"]),
      "rho": pick(rho, wall["rho"]),
      "inv_rho": pick(inv_rho, wall["inv_rho"]),
      "m": pick(m, wall["m"]),
      "p": pick(_wall_pressure(wall, fluid, g_dot_r), wall["p"]),
      "c0": pick(fluid["c0"], wall["c0"]),
      "rho0": pick(fluid["rho0"], wall["rho0"]),
      "gamma": pick(fluid["gamma"], wall["gamma"]),
      "B": pick(fluid["B"], wall["B"]),
      "air": pick(fluid["air"], wall["air"]),
  }
