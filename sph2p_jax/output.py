"""Run output: probes.csv, results.h5 with its .xdmf (ParaView), config.toml, summary.json.

Everything is written as the run goes and flushed after each record, so a run stopped
by Ctrl-C or killed keeps every completed row and snapshot. The XDMF index is rewritten
atomically (temporary file + rename) after each snapshot.

results.h5 layout:
  /snapshots/NNNNNN/{position [N,d], velocity [N,d], density [N], pressure [N],
                     phase [N], kind [N]}   attrs: time [s], step
  /probes/t [T], /probes/<name> [T]          (resizable, appended)
  attrs: config (the resolved scene as TOML), provenance (JSON)
"""
from __future__ import annotations

import csv
import json
import os
import platform
import subprocess

import h5py
import numpy as np

FIELDS = ("position", "velocity", "density", "pressure", "phase", "kind")


def provenance() -> dict:
  import jax
  from sph2p_jax import __version__
  try:
    here = os.path.dirname(os.path.abspath(__file__))
    res = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True,
                         text=True, timeout=5)
    commit = res.stdout.strip() if res.returncode == 0 and res.stdout.strip() else None
  except (OSError, subprocess.SubprocessError):
    commit = None
  return {"package": "sph2p_jax", "version": __version__, "git_commit": commit,
          "jax": jax.__version__, "device": str(jax.devices()[0]),
          "platform": platform.platform(), "processor": platform.processor()}


class RunWriter:
  """Streams probes and snapshots of one run into ``out_dir``."""

  def __init__(self, out_dir: str, probe_names, config_toml: str, dim: int):
    self.dir = out_dir
    self.names = list(probe_names)
    self.dim = dim
    self.snapshots: list[tuple[str, float, int]] = []
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, "config.toml"), "w") as f:
      f.write(config_toml)
    self._csv_file = open(os.path.join(out_dir, "probes.csv"), "w", newline="")
    self._csv = csv.writer(self._csv_file)
    self._csv.writerow(["t"] + self.names)
    self._csv_file.flush()
    self.h5 = h5py.File(os.path.join(out_dir, "results.h5"), "w", libver="latest")
    self.h5.attrs["config"] = config_toml
    self.h5.attrs["provenance"] = json.dumps(provenance())
    grp = self.h5.create_group("probes")
    for name in ["t"] + self.names:
      grp.create_dataset(name, shape=(0,), maxshape=(None,), dtype="f8", chunks=(256,))
    self.h5.create_group("snapshots")
    self.h5.swmr_mode = True
    self.h5.flush()

  def probe_row(self, t: float, values: dict) -> None:
    row = [t] + [values[n] for n in self.names]
    self._csv.writerow([repr(float(v)) for v in row])
    self._csv_file.flush()
    grp = self.h5["probes"]
    for name, v in zip(["t"] + self.names, row):
      ds = grp[name]
      ds.resize((ds.shape[0] + 1,))
      ds[-1] = v
    self.h5.flush()

  def snapshot(self, t: float, step: int, arrays: dict) -> None:
    key = f"{len(self.snapshots):06d}"
    grp = self.h5["snapshots"].create_group(key)
    grp.attrs["time"], grp.attrs["step"] = t, step
    for name in FIELDS:
      grp.create_dataset(name, data=np.asarray(arrays[name]))
    self.h5.flush()
    self.snapshots.append((key, t, int(np.asarray(arrays["position"]).shape[0])))
    self._write_xdmf()

  def _write_xdmf(self) -> None:
    geom = "XY" if self.dim == 2 else "XYZ"
    grids = []
    for key, t, n in self.snapshots:
      p = f"results.h5:/snapshots/{key}"
      attrs = [f'<Attribute Name="velocity" AttributeType="Vector" Center="Node">'
               f'<DataItem Dimensions="{n} {self.dim}" NumberType="Float" Precision="8" '
               f'Format="HDF">{p}/velocity</DataItem></Attribute>']
      for name, typ, prec in (("density", "Float", 8), ("pressure", "Float", 8),
                              ("phase", "Char", 1), ("kind", "Char", 1)):
        attrs.append(f'<Attribute Name="{name}" AttributeType="Scalar" Center="Node">'
                     f'<DataItem Dimensions="{n}" NumberType="{typ}" Precision="{prec}" '
                     f'Format="HDF">{p}/{name}</DataItem></Attribute>')
      grids.append(
          f'<Grid Name="t{key}" GridType="Uniform"><Time Value="{t!r}"/>'
          f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}"/>'
          f'<Geometry GeometryType="{geom}"><DataItem Dimensions="{n} {self.dim}" '
          f'NumberType="Float" Precision="8" Format="HDF">{p}/position</DataItem></Geometry>'
          + "".join(attrs) + "</Grid>")
    text = ('<?xml version="1.0" ?>\n<Xdmf Version="3.0"><Domain>'
            '<Grid Name="particles" GridType="Collection" CollectionType="Temporal">\n'
            + "\n".join(grids) + "\n</Grid></Domain></Xdmf>\n")
    path = os.path.join(self.dir, "results.xdmf")
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
      f.write(text)
    os.replace(tmp, path)

  def close(self) -> None:
    if self._csv_file and not self._csv_file.closed:
      self._csv_file.close()
    if self.h5 and self.h5.id.valid:
      self.h5.close()


def snapshot_arrays(state, physics) -> dict:
  """Host copies (float64) of what a snapshot holds."""
  from sph2p_jax.rhs import particle_fields
  p = particle_fields(state, physics).pressure
  return {"position": np.asarray(state.position, np.float64),
          "velocity": np.asarray(state.velocity, np.float64),
          "density": np.asarray(state.density, np.float64),
          "pressure": np.asarray(p, np.float64),
          "phase": np.asarray(state.phase, np.int8), "kind": np.asarray(state.kind, np.int8)}


def write_summary(out_dir: str, summary: dict) -> None:
  path = os.path.join(out_dir, "summary.json")
  tmp = path + ".tmp"
  with open(tmp, "w") as f:
    json.dump(summary, f, indent=2, default=float)
  os.replace(tmp, path)


def read_run(run_dir: str) -> dict:
  """A run back from its directory: probes (t and series), snapshots, config, provenance."""
  path = os.path.join(run_dir, "results.h5")
  if not os.path.exists(path):
    raise FileNotFoundError(f"no results.h5 in {run_dir}: is it a run directory?")
  with h5py.File(path, "r", libver="latest", swmr=True) as f:
    probes = {k: f["probes"][k][()] for k in f["probes"]}
    snaps = []
    for key in sorted(f["snapshots"]):
      g = f["snapshots"][key]
      snaps.append({"time": float(g.attrs["time"]), "step": int(g.attrs["step"]),
                    **{n: g[n][()] for n in FIELDS if n in g}})
    config = f.attrs["config"]
    prov = json.loads(f.attrs["provenance"])
  summary = None
  if os.path.exists(os.path.join(run_dir, "summary.json")):
    with open(os.path.join(run_dir, "summary.json")) as fh:
      summary = json.load(fh)
  return {"probes": probes, "snapshots": snaps, "config": config, "provenance": prov,
          "summary": summary}
