#!/usr/bin/env python
"""Time PySPH's own 2-D dam break (pysph.examples.dam_break_2d) at spacing dp.

Run with the venv made by setup_pysph.sh:

    OMP_NUM_THREADS=2 /tmp/peers/pysph-venv/bin/python \
        benchmarks/peers/run_pysph.py --dp 0.02 --steps 400

Prints one JSON line (last line of stdout).

What is timed: only the time-stepping loop.  ``Application.setup()`` (which
generates and compiles the Cython/OpenMP kernels, cached afterwards under
$HOME/.pysph) is not timed.  Inside ``solver.solve()`` we time from the end of
the first step to the end of the last one with a post-step hook, so the
initial acceleration evaluation and the first step are excluded as well;
``steps`` counts the timed steps only.

Why a subclass: the example builds its particle arrays with the *module*
constants ``h = hdx*0.03`` and ``m = 0.03**2*rho0`` whatever ``--dx`` says
(``create_particles`` passes ``h=h, m=m``).  The WCSPH scheme's h0/dt are taken
from ``self.h`` (correct), but the particles' own h and m would be wrong, and
with ``update_h`` (Ferrari) h is recomputed from m/rho anyway.  We override
``create_particles`` to set h = hdx*dp and m = rho0*dp**2 on both arrays.
"""
import argparse
import json
import os
import sys
import tempfile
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
    p.add_argument("--dp", type=float, default=0.02, help="particle spacing")
    p.add_argument("--steps", type=int, default=None,
                   help="number of timed steps (default: run to --tf)")
    p.add_argument("--tf", type=float, default=None,
                   help="final time (default 2.5 if --steps is not given)")
    p.add_argument("--hdx", type=float, default=1.3, help="h/dp (example default 1.3)")
    p.add_argument("--scheme", default="wcsph",
                   help="example scheme: wcsph (default), edac, aha, ...")
    p.add_argument("--threads", type=int, default=None,
                   help="OpenMP threads (default: $OMP_NUM_THREADS or 2)")
    p.add_argument("--no-openmp", action="store_true")
    p.add_argument("--workdir", default=None,
                   help="output/compile-cache dir (default $PEERS_DIR or /tmp/peers)")
    p.add_argument("--keep-home", action="store_true",
                   help="keep $HOME (PySPH caches compiled code in $HOME/.pysph)")
    return p.parse_args()


def main():
    a = parse()
    threads = a.threads or int(os.environ.get("OMP_NUM_THREADS", "2"))
    os.environ["OMP_NUM_THREADS"] = str(threads)
    work = a.workdir or os.environ.get("PEERS_DIR", "/tmp/peers")
    os.makedirs(work, exist_ok=True)
    if not a.keep_home:
        # Keep PySPH/compyle's compile caches out of the real home directory.
        home = os.path.join(work, "home")
        os.makedirs(home, exist_ok=True)
        os.environ["HOME"] = home

    import numpy as np
    import pysph
    from pysph.base.utils import get_particle_array
    import pysph.examples.dam_break_2d as db

    dp, hdx = a.dp, a.hdx
    rho0 = db.ro
    h_dp = hdx * dp
    m_dp = rho0 * dp ** 2

    class DamBreakDp(db.DamBreak2D):
        """DamBreak2D with particle h and mass consistent with --dx."""

        def create_particles(self):
            fluid, boundary = super().create_particles()
            assert abs(self.dx - dp) < 1e-12 and abs(self.h - h_dp) < 1e-12
            for pa in (fluid, boundary):
                pa.h[:] = self.h
                pa.m[:] = rho0 * self.dx ** 2
            return [fluid, boundary]

        def post_step(self, solver):
            self._t_steps.append(time.perf_counter())

    outdir = tempfile.mkdtemp(prefix="pysph_db_dp%g_" % dp, dir=work)
    argv = ["--dx", repr(dp), "--hdx", repr(hdx), "--scheme", a.scheme,
            "--disable-output", "-q", "-d", outdir, "--pfreq", "1000000000"]
    if not a.no_openmp:
        argv.append("--openmp")
    if a.steps is not None:
        # +1: the first step is not timed (see module docstring).
        argv += ["--max-steps", str(a.steps + 1)]
        argv += ["--tf", repr(a.tf if a.tf is not None else 1e9)]
    elif a.tf is not None:
        argv += ["--tf", repr(a.tf)]

    app = DamBreakDp(fname="dam_break_2d")
    app._t_steps = []
    t0 = time.perf_counter()
    app.setup(argv)           # builds particles, generates + compiles kernels
    t_setup = time.perf_counter() - t0
    fluid = app.particles[0]
    boundary = app.particles[1]
    assert fluid.name == "fluid" and boundary.name == "boundary"
    assert np.allclose(fluid.m, m_dp) and np.allclose(fluid.h, h_dp)

    b0 = _busy_s()
    t1 = time.perf_counter()
    app.solve()
    t_solve = time.perf_counter() - t1
    b1 = _busy_s()
    ts = app._t_steps
    steps = len(ts) - 1
    wall = ts[-1] - ts[0] if steps > 0 else float("nan")

    # Neighbour count of fluid particles (fluid + boundary sources) at the end,
    # as PySPH's NNPS sees it (kernel support radius_scale*h).
    nbr_mean = None
    try:
        from cyarray.carray import UIntArray
        nnps = app.nnps
        nnps.update()
        nbrs = UIntArray()
        nf = fluid.get_number_of_particles()
        counts = np.zeros(nf, dtype=np.int64)
        for src in (0, 1):
            nnps.set_context(src, 0)
            for i in range(nf):
                nnps.get_nearest_particles(src, 0, i, nbrs)
                counts[i] += nbrs.length
        nbr_mean = float(counts.mean())  # includes the particle itself
    except Exception as e:  # pragma: no cover - best effort only
        print("neighbour count failed: %r" % (e,), file=sys.stderr)

    nf = int(fluid.get_number_of_particles())
    nb = int(boundary.get_number_of_particles())
    n = nf + nb
    res = {
        "code": "pysph",
        "dp": dp,
        "n_particles": n,
        "n_fluid": nf,
        "steps": steps,
        "wall_s": round(wall, 4),
        "particle_steps_per_s": round(n * steps / wall, 1) if steps > 0 else None,
        "fluid_particle_steps_per_s": round(nf * steps / wall, 1) if steps > 0 else None,
        "threads": threads if not a.no_openmp else 1,
        "version": pysph.__version__,
        "neighbours_per_particle": nbr_mean,
        "scheme": a.scheme,
        "integrator": type(app.solver.integrator).__name__,
        "kernel": type(app.solver.kernel).__name__,
        "hdx": hdx,
        "sim_time": float(app.solver.t),
        "dt_last": float(app.solver.dt),
        "setup_s": round(t_setup, 2),
        "solve_s": round(t_solve, 3),
    }
    import shutil
    shutil.rmtree(outdir, ignore_errors=True)
    # Other work on the machine skews these numbers (OpenMP badly so):
    # CPU seconds used by *other* processes during the timed loop, and ours.
    res["own_cpu_s"] = round(b1[1] - b0[1], 2)
    res["other_cpu_s"] = round((b1[0] - b0[0]) - (b1[1] - b0[1]), 2)
    print(json.dumps(res))


if __name__ == "__main__":
    main()
