"""Probes read on a run's snapshots after the run, as DualSPHysics' MeasureTool reads its
saved parts: a sensor placed after the fact, at the snapshots' instants.

``measure(run_dir, fragments)`` rebuilds the run's scene from its config.toml with the
fragments' probe tables laid over it (a ``[[probes.pressure]]`` list of a fragment
replaces the run's pressure probes, and so on per kind: the fragment names what to
read), puts each snapshot's positions, velocities and densities into the scene's state
(the particles in the scene's order, which a run never changes; a wall's density as
the pair loop had it: its own evolved one under dbc, the built one under the other
models, whose snapshots hold the wall model's value instead) and evaluates the probes of
``probes.from_config`` on it, the same functions a run evaluates at its output instants.
A fragment may change the probes only: the snapshots are of the run's physics.
"""
from __future__ import annotations

import os

import numpy as np

from sph2p_jax.io import config as config_mod, output, spec as spec_mod
from sph2p_jax.io.config import ConfigError

MEASURE = output.MEASURE     # the default file of ``python -m sph2p_jax measure DIR``
# a run directory's own files, which measure's output may not replace (with snapshots/)
RUN_FILES = (output.CONFIG, output.PROBES, output.PROVENANCE, output.INDEX, "summary.json",
             "checkpoint.h5")


def check_out(run_dir: str, out: str, force: bool) -> None:
  """Raises ValueError (one line) where measure's output file ``out`` would replace one
  of the run's own files or a snapshot, lies in a missing directory or is a directory,
  or exists without ``force``."""
  target = os.path.realpath(out)
  run = os.path.realpath(run_dir)
  if os.path.dirname(target) == run and os.path.basename(target) in RUN_FILES or \
      target.startswith(os.path.join(run, output.SNAPSHOTS) + os.sep):
    raise ValueError(f"--out {out} is one of the run's own files: write elsewhere")
  if os.path.isdir(target):
    raise ValueError(f"--out {out} is a directory: give a file name")
  if not os.path.isdir(os.path.dirname(target)):
    raise ValueError(f"--out {out}: its directory does not exist")
  if os.path.exists(target) and not force:
    raise ValueError(f"{out} exists: give another --out, or --force to replace it")


def run_config(run_dir: str, fragments=(), overrides=()) -> dict:
  """The run's stored scene with the fragments and overrides laid over it, validated;
  ConfigError where they change anything but the probes."""
  path = os.path.join(run_dir, output.CONFIG)
  if not os.path.isfile(path):
    raise FileNotFoundError(f"{run_dir} holds no {output.CONFIG}: is it a run directory?")
  base = config_mod.stored(config_mod.read_toml(path))
  raw = base
  for frag in fragments or ():
    raw = config_mod.merge_fragment(raw, config_mod.read_toml(frag), os.fspath(frag))
  cfg = config_mod.validate(config_mod.apply_overrides(raw, overrides))
  ran = config_mod.validate(base)
  for section in cfg:
    if section != "probes" and cfg[section] != ran.get(section):
      changed = sorted(k for k in set(cfg[section]) | set(ran.get(section, {}))
                       if cfg[section].get(k) != ran.get(section, {}).get(k))
      raise ConfigError(f"{section}.{changed[0]}" if changed else section,
                        "measure reads the run's snapshots, which are of the run's scene: "
                        "a fragment or --set may change [probes] only")
  return cfg


def snapshot_states(scene, run_dir: str):
  """(t, state) of every snapshot of the run, in time order, one at a time (module doc)."""
  import jax.numpy as jnp
  from sph2p_jax.physics.state import BOUNDARY, as_built
  files = output.snapshot_files(run_dir)
  if not files:
    raise FileNotFoundError(f"{run_dir} holds no snapshots (output.snapshots was off, or "
                            "the run stopped before its first): nothing to measure")
  st0 = scene.state
  dtype = st0.position.dtype
  walls_fixed = (np.asarray(st0.kind) == BOUNDARY) & (scene.physics.wall_model != "dbc")
  for _, path in files:
    try:
      snap = output.read_snapshot(path)
    except (OSError, KeyError) as err:
      raise ValueError(f"{path} cannot be read ({err}): a damaged snapshot") from None
    kind = np.asarray(snap["kind"])            # an excluded particle (kind 2) was fluid
    if snap["position"].shape != tuple(st0.position.shape) or not (
        np.array_equal(as_built(kind), np.asarray(st0.kind))
        and np.array_equal(snap["phase"], np.asarray(st0.phase))):
      raise ValueError(f"{path}: its particles are not those of the run's scene "
                       f"({snap['position'].shape[0]} against {st0.position.shape[0]}, "
                       "or another kind or phase)")
    rho = np.where(walls_fixed, np.asarray(st0.density, np.float64), snap["density"])
    v = jnp.asarray(snap["velocity"], dtype)
    yield snap["time"], st0.replace(
        kind=jnp.asarray(kind, st0.kind.dtype),
        position=jnp.asarray(snap["position"], dtype), velocity=v, velocity_prev=v,
        density=jnp.asarray(rho, dtype), density_prev=jnp.asarray(rho, dtype),
        time=jnp.asarray(snap["time"], dtype))


def measure(run_dir: str, fragments=(), overrides=()) -> dict:
  """{"t": [S] s, probe name: [S]} of the probes (the run's, or the fragments') at every
  snapshot of the run."""
  import jax
  from sph2p_jax.io import scene as scene_mod
  from sph2p_jax.measure import probes
  spec = spec_mod.of(run_config(run_dir, fragments, overrides))
  sc = scene_mod.build(spec)
  fns = probes.from_config(spec, sc.physics)
  if not fns:
    raise ConfigError("probes", "no probes to read: give them in a fragment (--with)")
  read = jax.jit(lambda st: {name: fn(st) for name, fn in fns.items()})
  rows = [(t, jax.device_get(read(st))) for t, st in snapshot_states(sc, run_dir)]
  table = {"t": np.array([t for t, _ in rows])}
  for name in fns:
    table[name] = np.array([float(r[name]) for _, r in rows])
  return table
