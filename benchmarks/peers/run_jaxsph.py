#!/usr/bin/env python
"""Time jax-sph 0.1.0 (PyPI wheel) on its 2-D dam break at spacing dp.

Run with the venv made by setup_jaxsph.sh (Python 3.10, jax 0.4.29, CPU):

    /tmp/peers/jaxsph-venv/bin/python benchmarks/peers/run_jaxsph.py --dp 0.02 --steps 400

Prints one JSON line (last line of stdout).

The wheel ships the library (jax_sph.*) but not the repository's main.py or
cases/ folder, so this runner rebuilds the dam-break case ("db") itself as a
``jax_sph.case_setup.SimulationSetup`` subclass with the parameters of the
repository's cases/db.yaml (Colagrossi 2003 dam break, nondimensional):
fluid column L x H = 2 x 1, tank L_wall x H_wall = 5.366 x 2, g = 1,
u_ref = sqrt(2), c_ref = 10 u_ref, viscosity 5e-5, 3 wall layers,
density evolution, artificial viscosity alpha = 0.1, "bc trick" (dummy
wall particles with extrapolated pressure), dt = 3e-4 at dx = 0.02 (we scale
it as 0.015*dp so it stays inside the CFL bound at smaller dp).  The solver
defaults are those of jax_sph.defaults: standard WCSPH ("SPH"), quintic
spline kernel with h = dx (cutoff 3h), Tait EoS gamma = 1, semi-implicit
Euler, neighbour list "jaxmd_vmap" rebuilt every step, float64.

The driver loop mirrors jax_sph.simulate.simulate() without writing output:
one jitted ``advance`` call to compile (not timed), then ``--steps`` timed
steps, with the same buffer-overflow re-allocation rule; the clock stops
after ``block_until_ready`` on the final state.
"""
import argparse
import json
import os
import sys
import time


def _busy_s():
    """(all-CPU busy seconds from /proc/stat, this process's CPU seconds)."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
        busy = (sum(v[:8]) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        busy = float("nan")
    t = os.times()
    return busy, t.user + t.system


def parse():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--dp", type=float, default=0.02, help="particle spacing dx")
    p.add_argument("--steps", type=int, default=None, help="timed steps")
    p.add_argument("--tf", type=float, default=None,
                   help="final (nondimensional) time, if --steps is not given")
    p.add_argument("--dt", type=float, default=None,
                   help="time step (default 0.015*dp, = db.yaml's 3e-4 at dp=0.02)")
    p.add_argument("--dtype", default="float64", choices=["float64", "float32"])
    p.add_argument("--kernel", default="QSK", choices=["QSK", "WC2K"])
    p.add_argument("--nl-backend", default="jaxmd_vmap",
                   choices=["jaxmd_vmap", "jaxmd_scan", "matscipy"])
    p.add_argument("--threads", type=int, default=None,
                   help="limit XLA CPU threads (default: all cores)")
    return p.parse_args()


def main():
    a = parse()
    if a.threads:
        os.environ["XLA_FLAGS"] = (
            os.environ.get("XLA_FLAGS", "")
            + " --xla_cpu_multi_thread_eigen=true"
            + " intra_op_parallelism_threads=%d" % a.threads
        ).strip()
    os.environ.setdefault("JAX_PLATFORMS", "cpu")

    import jax
    if a.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np
    from omegaconf import OmegaConf

    from jax_sph import partition
    from jax_sph.case_setup import SimulationSetup
    from jax_sph.defaults import defaults
    from jax_sph.integrator import si_euler
    from jax_sph.jax_md.partition import Sparse
    from jax_sph.solver import WCSPH
    from jax_sph.utils import Tag, pos_box_2d, pos_init_cartesian_2d

    dp = a.dp
    dt = a.dt if a.dt is not None else 0.015 * dp
    n_steps = a.steps
    t_end = (n_steps + 1) * dt if n_steps is not None else (a.tf or 0.3)

    # Parameters of the repository's cases/db.yaml (see module docstring).
    over = OmegaConf.create({
        "config": "db.yaml",   # only used by SimulationSetup for the case name
        "dtype": a.dtype,
        "case": {
            "source": "db.py", "mode": "sim", "dim": 2, "dx": dp,
            "g_ext_magnitude": 1.0, "u_ref": 2.0 ** 0.5, "viscosity": 5e-5,
            "special": {"L_wall": 5.366, "H_wall": 2.0, "L": 2.0, "H": 1.0,
                        "W": 0.2, "box_offset": 0.1},
        },
        "solver": {"is_bc_trick": True, "density_evolution": True,
                   "artificial_alpha": 0.1, "t_end": t_end, "dt": dt},
        "kernel": {"name": a.kernel},
        "nl": {"backend": a.nl_backend},
        "io": {"write_type": [], "write_every": 10**9},
    })
    cfg = OmegaConf.merge(defaults, over)

    class DamBreak(SimulationSetup):
        """2-D dam break: water column in the lower-left corner of a box."""

        def __init__(self, cfg):
            super().__init__(cfg)
            self.offset_vec = np.ones(2) * cfg.solver.n_walls * cfg.case.dx

        def _box_size2D(self, n_walls):
            sp, d = self.special, self.case.dx
            pad = 2 * n_walls * d + sp.box_offset
            return np.array([sp.L_wall + pad, sp.H_wall + pad])

        def _box_size3D(self, n_walls):
            raise NotImplementedError

        def _init_walls_2d(self, dx, n_walls):
            sp = self.special
            return pos_box_2d(np.array([sp.L_wall, sp.H_wall]), dx, n_walls)

        def _init_walls_3d(self, dx, n_walls):
            raise NotImplementedError

        def _init_pos2D(self, box_size, dx, n_walls):
            sp = self.special
            r_f = n_walls * dx + pos_init_cartesian_2d(np.array([sp.L, sp.H]), dx)
            r_w = self._init_walls_2d(dx, n_walls)
            tag = np.concatenate([np.full(len(r_w), Tag.SOLID_WALL, dtype=int),
                                  np.full(len(r_f), Tag.FLUID, dtype=int)])
            return np.concatenate([r_w, r_f]), tag

        def _init_pos3D(self, box_size, dx, n_walls):
            raise NotImplementedError

        def _init_velocity2D(self, r):
            return jnp.zeros_like(r)

        def _init_velocity3D(self, r):
            return jnp.zeros_like(r)

        def _external_acceleration_fn(self, r):
            return jnp.zeros_like(r).at[:, 1].set(-self.case.g_ext_magnitude)

        def _boundary_conditions_fn(self, state):
            wall = state["tag"] == Tag.SOLID_WALL
            for k in ("u", "v", "dudt", "dvdt"):
                state[k] = jnp.where(wall[:, None], 0.0, state[k])
            state["p"] = jnp.where(wall, 0.0, state["p"])
            return state

    case = DamBreak(cfg)
    (cfg, box_size, state, g_ext_fn, bc_fn, nw_fn, eos_fn, key,
     displacement_fn, shift_fn) = case.initialize()

    solver = WCSPH(
        displacement_fn, eos_fn, g_ext_fn, cfg.case.dx, cfg.case.dim,
        cfg.solver.dt, cfg.case.c_ref, cfg.solver.eta_limiter,
        cfg.solver.name, cfg.kernel.name, cfg.solver.is_bc_trick,
        cfg.solver.density_evolution, cfg.solver.artificial_alpha,
        cfg.solver.free_slip, cfg.solver.density_renormalize,
        cfg.solver.heat_conduction,
    )
    forward = solver.forward_wrapper()
    neighbor_fn = partition.neighbor_list(
        displacement_fn, box_size, r_cutoff=solver._kernel_fn.cutoff,
        backend=cfg.nl.backend, capacity_multiplier=1.25, mask_self=False,
        format=Sparse, num_particles_max=state["r"].shape[0],
        num_partitions=cfg.nl.num_partitions, pbc=np.array(cfg.case.pbc),
    )
    num_particles = int((state["tag"] != Tag.PAD_VALUE).sum())
    neighbors = neighbor_fn.allocate(state["r"], num_particles=num_particles)
    advance = jax.jit(si_euler(cfg.solver.tvf, forward, shift_fn, bc_fn, nw_fn))

    # Compile (and compute initial accelerations), as simulate() does.
    t0 = time.perf_counter()
    _s, _n = advance(0.0, state, neighbors)
    _s["v"].block_until_ready()
    t_compile = time.perf_counter() - t0

    steps = n_steps if n_steps is not None else cfg.solver.sequence_length
    realloc = 0
    dt = cfg.solver.dt
    b0 = _busy_s()
    t1 = time.perf_counter()
    for _ in range(steps):
        state_, neighbors_ = advance(dt, state, neighbors)
        if neighbors_.did_buffer_overflow:
            realloc += 1
            neighbors = neighbor_fn.allocate(state["r"], num_particles=num_particles)
            state, neighbors = advance(dt, state, neighbors)
        else:
            state, neighbors = state_, neighbors_
    state["v"].block_until_ready()
    wall = time.perf_counter() - t1
    b1 = _busy_s()

    tag = np.asarray(state["tag"])
    nf = int((tag == Tag.FLUID).sum())
    n = num_particles
    # Neighbours of fluid particles (all sources, self included), as in PySPH's count.
    idx = np.asarray(neighbors.idx)
    valid = idx[0] < n
    counts = np.bincount(idx[0][valid], minlength=n)  # list is symmetric
    nbr_fluid = float(counts[tag == Tag.FLUID].mean())

    import importlib.metadata as md
    res = {
        "code": "jax-sph",
        "dp": dp,
        "n_particles": n,
        "n_fluid": nf,
        "steps": steps,
        "wall_s": round(wall, 4),
        "particle_steps_per_s": round(n * steps / wall, 1),
        "fluid_particle_steps_per_s": round(nf * steps / wall, 1),
        "threads": a.threads or os.cpu_count(),
        "version": md.version("jax-sph"),
        "neighbours_per_particle": nbr_fluid,
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "dtype": a.dtype,
        "kernel": a.kernel,
        "h_over_dp": 1.3 if a.kernel == "WC2K" else 1.0,
        "cutoff_over_dp": float(solver._kernel_fn.cutoff / dp),
        "nl_backend": a.nl_backend,
        "nl_capacity": int(idx.shape[1]),
        "nl_reallocations": realloc,
        "dt": dt,
        "sim_time": dt * steps,
        "compile_s": round(t_compile, 2),
        "u_max": float(jnp.max(jnp.linalg.norm(state["u"], axis=1))),
    }
    # Other work on the machine skews these numbers (OpenMP badly so):
    # CPU seconds used by *other* processes during the timed loop, and ours.
    res["own_cpu_s"] = round(b1[1] - b0[1], 2)
    res["other_cpu_s"] = round((b1[0] - b0[0]) - (b1[1] - b0[1]), 2)
    print(json.dumps(res))


if __name__ == "__main__":
    main()
