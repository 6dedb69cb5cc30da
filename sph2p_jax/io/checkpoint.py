"""Checkpoints: everything needed to continue a run exactly, in DIR/checkpoint.h5.

A checkpoint is taken at an output instant (the driver's chunk boundaries), so that a
resumed run meets the same output instants, runs the same chunks and takes the same
steps as a run that was never stopped. It holds:

  /state/<field>          every ParticleState field in its own dtype: both Verlet levels
                          (velocity, velocity_prev, density, density_prev), time, step,
                          dt_prev, and mass, phase, kind
  /neighbours/idx         the neighbour list as it was (pairs built at reference_position)
  /neighbours/reference_position
     attrs max_occupancy  its capacity (a static shape: the resumed run gets exactly it)
           cell_list_capacity (-1: no cell list), error_code, format, method
  /health/<field>         the health record (dt_first keeps the DT_COLLAPSE floor)
  attrs  next_output      index of the next output instant (= probe rows written)
         snapshots        snapshot files written (output.py)
         config           the resolved scene as TOML
         stats            the driver's counters so far (JSON), wall_s included
         time, step, format_version, sph2p_jax version

``save`` writes a temporary file next to ``path``, flushes and fsyncs it, then
``os.replace``s it: a kill at any moment leaves either the old checkpoint or the new one.
Restoring the neighbour list as it was (not a fresh allocation) matters for
bit-identical resumes: a fresh list is built at other positions, so the pairs inside
the skin, their order and the capacity differ, and the sums in the rhs round differently.
"""
from __future__ import annotations

import json
import os

import h5py
import numpy as np

from sph2p_jax.io import output

FORMAT_VERSION = 2   # 2: scenes have [walls] (mirror by default); a version-1 run was DBC
STATE_FIELDS = ("position", "velocity", "density", "velocity_prev", "density_prev",
                "mass", "phase", "kind", "time", "step", "dt_prev")
HEALTH_FIELDS = ("t_target", "dt_first", "dt_min", "cause", "bad_step", "bad_time",
                 "rebuilds", "confined")
NAME = output.CHECKPOINT     # DIR/checkpoint.h5 (output.py cleans its .tmp on resume)


class CheckpointError(ValueError):
  """A checkpoint is missing, unreadable or does not fit the run; str() is one line."""


def path_in(run_dir: str) -> str:
  return os.path.join(run_dir, NAME)


def save(path: str, *, state, nbrs, health, next_output: int, snapshots: int,
         config_toml: str, stats: dict | None = None, search=None) -> int:
  """Writes a checkpoint atomically; returns its size in bytes.

  state: ParticleState; nbrs: the jax-md NeighborList in use at that instant; health:
  the driver's Health record; next_output: output instants completed so far; snapshots:
  snapshots written so far; stats: the driver's counters (JSON-able dict).
  """
  from sph2p_jax import __version__
  host = {f: np.asarray(getattr(state, f)) for f in STATE_FIELDS}
  hl = {f: np.asarray(getattr(health, f)) for f in HEALTH_FIELDS}
  from sph2p_jax.numerics import neighbours
  nb = neighbours.saved(nbrs, search)
  tmp = path + ".tmp"
  if os.path.exists(tmp):
    os.remove(tmp)
  with h5py.File(tmp, "w") as f:
    g = f.create_group("state")
    for name, arr in host.items():
      g.create_dataset(name, data=arr)
    g = f.create_group("neighbours")
    g.create_dataset("idx", data=nb["idx"])
    g.create_dataset("reference_position", data=nb["reference_position"])
    g.attrs["max_occupancy"] = nb["max_occupancy"]
    g.attrs["cell_list_capacity"] = (-1 if nb["cell_list_capacity"] is None
                                     else nb["cell_list_capacity"])
    for name in ("error_code", "format", "method"):
      g.attrs[name] = nb[name]
    g = f.create_group("health")
    for name, arr in hl.items():
      g.create_dataset(name, data=arr)
    f.attrs["format_version"] = FORMAT_VERSION
    f.attrs["version"] = __version__
    f.attrs["next_output"] = int(next_output)
    f.attrs["snapshots"] = int(snapshots)
    f.attrs["config"] = config_toml
    f.attrs["stats"] = json.dumps(stats or {})
    f.attrs["time"] = float(host["time"])
    f.attrs["step"] = int(host["step"])
  with open(tmp, "rb+") as fh:
    os.fsync(fh.fileno())
  os.replace(tmp, path)
  try:
    dfd = os.open(os.path.dirname(os.path.abspath(path)), os.O_RDONLY)
    try:
      os.fsync(dfd)
    finally:
      os.close(dfd)
  except OSError:
    pass
  return os.path.getsize(path)


def load(path: str) -> dict:
  """A checkpoint back as host (NumPy) arrays; raises CheckpointError.

  Keys: state (field -> array), neighbours (idx, reference_position, max_occupancy,
  cell_list_capacity (None if no cell list), error_code, format, method), health
  (field -> array), next_output, snapshots, config, stats, time, step, version.
  """
  if not os.path.exists(path):
    raise CheckpointError(f"no checkpoint: {path} does not exist")
  try:
    with h5py.File(path, "r") as f:
      version = int(f.attrs["format_version"])
      if version != FORMAT_VERSION:
        raise CheckpointError(f"{path}: checkpoint format {version}, this version reads "
                              f"{FORMAT_VERSION} (format 1 runs had DBC walls, which the "
                              f"defaults no longer are): start the run again")
      state = {n: f["state"][n][()] for n in STATE_FIELDS}
      g = f["neighbours"]
      cap = int(g.attrs["cell_list_capacity"])
      neighbours = {"idx": g["idx"][()], "reference_position": g["reference_position"][()],
                    "max_occupancy": int(g.attrs["max_occupancy"]),
                    "cell_list_capacity": None if cap < 0 else cap,
                    "error_code": int(g.attrs["error_code"]),
                    "format": str(g.attrs["format"]), "method": str(g.attrs["method"])}
      # a checkpoint from before the rebuild counter (2026-12-18) or the confined one
      # (2026-12-25) starts it at 0
      health = {n: f["health"][n][()] if n in f["health"] else np.int32(0)
                for n in HEALTH_FIELDS}
      out = {"state": state, "neighbours": neighbours, "health": health,
             "next_output": int(f.attrs["next_output"]),
             "snapshots": int(f.attrs["snapshots"]), "config": str(f.attrs["config"]),
             "stats": json.loads(f.attrs["stats"]), "time": float(f.attrs["time"]),
             "step": int(f.attrs["step"]), "version": str(f.attrs["version"])}
  except CheckpointError:
    raise
  except (OSError, KeyError, ValueError, TypeError) as err:
    raise CheckpointError(f"{path} is not a readable checkpoint: "
                          f"{' '.join(str(err).split())}") from None
  n = state["position"].shape[0]
  for name in STATE_FIELDS[:8]:
    if state[name].shape[:1] != (n,):
      raise CheckpointError(f"{path}: state.{name} has shape {state[name].shape}, "
                            f"expected {n} rows")
  return out


def to_state(ck: dict):
  """The checkpoint's ParticleState as device arrays of the saved dtypes.

  Needs float64 enabled (jax_enable_x64) when the checkpoint is float64: the scene
  build enables it for numerics.precision = "float64".
  """
  import jax.numpy as jnp
  from sph2p_jax.physics.state import ParticleState
  fields = {}
  for name, arr in ck["state"].items():
    dev = jnp.asarray(arr)
    if dev.dtype != arr.dtype:
      raise CheckpointError(f"state.{name} is {arr.dtype} in the checkpoint but would load "
                            f"as {dev.dtype}: enable float64 (jax_enable_x64)")
    fields[name] = dev
  return ParticleState(**fields)


def to_health(ck: dict):
  import jax.numpy as jnp
  from sph2p_jax.numerics.health import Health
  return Health(**{n: jnp.asarray(v) for n, v in ck["health"].items()})


def to_neighbours(ck: dict, search):
  """The neighbour list exactly as it was saved (``NeighbourSearch.restore``); raises
  CheckpointError when it cannot be the scene's search's."""
  try:
    return search.restore(ck["neighbours"])
  except ValueError as err:
    raise CheckpointError(f"{err}: the checkpoint cannot continue with this scene's "
                          "neighbour search") from None
