"""Small scenes shared by the tests, and ParaView's view of a run directory."""
import json
import os
import shutil
import subprocess

import jax.numpy as jnp
import numpy as np

from sph2p_jax.physics.params import make_physics
from sph2p_jax.physics.state import AIR, BOUNDARY, FLUID, WATER, make_state


def random_cloud(n=120, dim=2, seed=0, two_phase=True, boundary=True, dtype=jnp.float64,
                 dp=0.02, speed=0.5):
  """A jittered lattice of mixed particles with random velocities and densities."""
  rng = np.random.default_rng(seed)
  side = int(np.ceil(n ** (1 / dim)))
  grid = np.stack(np.meshgrid(*[np.arange(side)] * dim, indexing="ij"), -1).reshape(-1, dim)[:n]
  x = (grid + 0.5) * dp + rng.uniform(-0.25, 0.25, size=(n, dim)) * dp
  phase = np.where(x[:, -1] > side * dp / 2, AIR, WATER) if two_phase else np.full(n, WATER)
  kind = np.where(x[:, 0] < 1.2 * dp, BOUNDARY, FLUID) if boundary else np.full(n, FLUID)
  phase = np.where(kind == BOUNDARY, WATER, phase)
  rho0 = np.where(phase == AIR, 1.29, 1000.0)
  rho = rho0 * (1 + rng.uniform(-0.01, 0.01, n))
  v = rng.normal(size=(n, dim)) * speed * (kind == FLUID)[:, None]
  m = rho0 * dp**dim
  return make_state(x, v, rho, m, phase, kind, dtype)


TINY_TANK = {"dp": 0.04, "tank": [0.48, 0.32], "air": True,
             "water": [{"origin": [0.0, 0.0], "size": [0.16, 0.2]}]}
PROBE_P = {"name": "P", "point": [0.48, 0.04]}      # on the tiny tank's impact wall


def tiny_dam_break(t_end, every=0.01, snapshot_every=None, probes=None, scene=None,
                   **sections):
  """The raw config of the suite's one tiny dam break: a 0.16 m x 0.2 m column in a
  0.48 m x 0.32 m tank with air at dp 0.04 (a few hundred particles), to ``t_end`` [s],
  output every ``every`` (snapshots too unless ``snapshot_every``), the probe P on the
  impact wall unless ``probes`` (a [probes] table) says otherwise. ``scene``: scene keys
  to change; ``sections``: other tables (time keys go with t_end)."""
  raw = {"scene": {**json.loads(json.dumps(TINY_TANK)), **(scene or {})},
         "time": {"t_end": t_end, **sections.pop("time", {})},
         "probes": probes if probes is not None else {"pressure": [dict(PROBE_P)]},
         "output": {"every": every,
                    "snapshot_every": every if snapshot_every is None else snapshot_every}}
  raw.update(json.loads(json.dumps(sections)))
  return raw


def write_run_dir(path, cfg_toml: str, t, cols: dict, summary: dict):
  """A run directory as the driver leaves it, for the measure modules' tests: config.toml
  (``cfg_toml``), probes.csv (t and each column of ``cols``, full precision), an empty
  provenance.json and ``summary``."""
  os.makedirs(path, exist_ok=True)
  with open(os.path.join(path, "config.toml"), "w") as f:
    f.write(cfg_toml)
  rows = ["t," + ",".join(cols)] + [",".join([f"{ti:.17g}"] + [f"{cols[n][i]:.17g}" for n in cols])
                                    for i, ti in enumerate(t)]
  with open(os.path.join(path, "probes.csv"), "w") as f:
    f.write("\n".join(rows) + "\n")
  with open(os.path.join(path, "provenance.json"), "w") as f:
    json.dump({}, f)
  with open(os.path.join(path, "summary.json"), "w") as f:
    json.dump(summary, f)


def physics_for(state, dp=0.02, **kw):
  dim = state.dim
  g = [0.0] * (dim - 1) + [-9.81]
  kw.setdefault("two_phase", bool(np.any(np.asarray(state.phase) == AIR)))
  kw.setdefault("u_max", 2.0)
  # the physics these unit tests were written with (make_physics' own defaults until
  # 2026-12-17; it takes the scene defaults since): pinned, so the numbers they assert hold
  for key, value in (("visc_alpha", 0.1), ("viscosity_form", "all_pairs"),
                     ("wall_model", "mirror")):
    kw.setdefault(key, value)
  return make_physics(dim=dim, dp=dp, gravity=kw.pop("gravity", g), water_depth=0.3,
                      h_factor=kw.pop("h_factor", 1.5), dtype=state.density.dtype, **kw)


PARAVIEW_SCRIPT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                               "scripts", "paraview_run.py")


def paraview_check(*run_dirs, timeout=120) -> list:
  """What ParaView's Xdmf3 reader reads from each run directory (scripts/paraview_run.py
  check, under pvpython): a list of {dir, steps: [{time, points, cells, arrays, density,
  bounds}]}. Skips the test, saying how to install it, where pvpython is missing."""
  import pytest
  if shutil.which("pvpython") is None:
    pytest.skip("pvpython not found: apt-get install paraview python3-paraview")
  proc = subprocess.run(["pvpython", PARAVIEW_SCRIPT, "check", *run_dirs],
                        capture_output=True, text=True, timeout=timeout)
  assert proc.returncode == 0, proc.stderr[-3000:]
  found = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
  assert [f["dir"] for f in found] == list(run_dirs), proc.stdout[-3000:]
  return found
