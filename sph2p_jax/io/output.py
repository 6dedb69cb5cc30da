"""Run output: every file of a run directory, written, continued after a resume, cut back
and read back.

  DIR/config.toml              the resolved scene (TOML)
  DIR/provenance.json          package, git commit, source sha256, jax, device, platform,
                               compiler options
  DIR/probes.csv               t and one column a probe, one row an output instant
  DIR/snapshots/part_NNNNNN.h5 one snapshot a file: position [N,d], velocity [N,d],
                               density [N], pressure [N], phase [N], kind [N],
                               vertices [N] (0..N-1, the XDMF topology); attrs time [s], step.
                               A wall particle's density and pressure are those its
                               wall model gives it (rhs.wall_values: adami's pressure,
                               mdbc's density, dbc's own)
  DIR/results.xdmf             the snapshots' index for ParaView (XDMF 3, temporal)
  DIR/summary.json             at the end (run.py)

The guarantee: between two writes every file is closed and whole, so that any client
(``h5py.File(path, "r")``, ParaView's Xdmf3 reader) opens it without flags, also after
``kill -9``. A whole file (snapshot, index, config, provenance, summary) is written to
``NAME.tmp``, closed and renamed over NAME (``os.replace`` is atomic on POSIX); the index
is rewritten after its snapshot is renamed, so every snapshot it names exists. probes.csv
grows by one flushed row per write: a kill leaves at most its last line cut short, and
readers skip it. Records reach the operating system, not the disk (no fsync).
"""
from __future__ import annotations

import csv
import glob
import hashlib
import io
import json
import os
import platform
import re
import subprocess

import h5py
import numpy as np

FIELDS = ("position", "velocity", "density", "pressure", "phase", "kind")
PROBES = "probes.csv"
CONFIG = "config.toml"
PROVENANCE = "provenance.json"
INDEX = "results.xdmf"
SUMMARY = "summary.json"
MEASURE = "measure.csv"     # the default file of ``python -m sph2p_jax measure DIR``
FIGURES = "figures"         # ``python -m sph2p_jax plot DIR``'s
SNAPSHOTS = "snapshots"
CHECKPOINT = "checkpoint.h5"  # checkpoint.NAME (checkpoint.py reads and writes it)
_PART = re.compile(r"part_(\d{6})\.h5")


class RunFilesError(ValueError):
  """A run directory's files do not hold what a checkpoint counts; str() is one line."""


def source_sha256(root: str | None = None) -> str:
  """sha256 over the package's own files (sources and shipped data; their paths inside
  the package and their bytes, in sorted order; no __pycache__): what code ran, also
  with uncommitted edits or without git, where a commit names only the last commit.
  root: the folder to hash (the installed package unless given)."""
  root = root or os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  digest = hashlib.sha256()
  for here, dirs, files in os.walk(root):
    dirs[:] = sorted(d for d in dirs if d != "__pycache__")
    for name in sorted(files):
      if name.endswith((".pyc", ".pyo")):
        continue
      path = os.path.join(here, name)
      digest.update(os.path.relpath(path, root).replace(os.sep, "/").encode() + b"\0")
      with open(path, "rb") as f:
        digest.update(hashlib.sha256(f.read()).digest())
  return digest.hexdigest()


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
  from sph2p_jax.numerics import compiler
  return {"package": "sph2p_jax", "version": __version__, "git_commit": commit,
          "source_sha256": source_sha256(),
          "jax": jax.__version__, "device": str(jax.devices()[0]),
          "platform": platform.platform(), "processor": platform.processor(),
          "compiler_options": compiler.options()}


def snapshot_path(run_dir: str, k: int) -> str:
  """DIR/snapshots/part_NNNNNN.h5 of snapshot k (numbered from 0, the run's first)."""
  return os.path.join(run_dir, SNAPSHOTS, f"part_{k:06d}.h5")


def snapshot_files(run_dir: str) -> list[tuple[int, str]]:
  """(k, path) of the snapshot files in run_dir, by k; temporary files are not listed."""
  found = []
  for path in glob.glob(os.path.join(run_dir, SNAPSHOTS, "part_*.h5")):
    m = _PART.fullmatch(os.path.basename(path))
    if m:
      found.append((int(m.group(1)), path))
  return sorted(found)


class RunWriter:
  """Writes the probes and snapshots of one run into ``out_dir`` as the run goes.

  resume: None starts the directory afresh (snapshot files and an index left by an
  earlier run there are removed); ``(rows, n_snapshots[, t])`` of a checkpoint (t: its
  instant [s]) continues it: probes.csv and the snapshots are first cut back to that
  instant (a run killed after its checkpoint wrote more), config.toml is rewritten with
  ``config_toml``, and what was read from the earlier part goes (``_remove_derived``).
  Raises RunFilesError, before changing anything, if the files hold less than the
  checkpoint, or rows whose t does not increase or whose last is not at t (probes.csv
  edited after the run wrote it).
  ``snapshots`` lists (time, particles) of the snapshots written so far, ``rows`` the
  probe rows (t, then the probes' values).
  """

  def __init__(self, out_dir: str, probe_names, config_toml: str, dim: int,
               resume: tuple | None = None):
    self.dir = out_dir
    self.names = list(probe_names)
    self.dim = dim
    if resume is None:
      self.snapshots, self.rows = _start(out_dir, self.names, config_toml), []
    else:
      self.snapshots, self.rows = _cut_back(out_dir, self.names, config_toml, dim, *resume)
    self._csv_file = open(os.path.join(out_dir, PROBES), "a", newline="")
    self._csv = csv.writer(self._csv_file, lineterminator="\n")

  def probe_row(self, t: float, values: dict) -> None:
    """Appends the row of output instant t (values: probe name -> value), flushed."""
    row = [float(t)] + [float(values[n]) for n in self.names]
    self._csv.writerow([repr(v) for v in row])   # repr: the float64 exactly
    self._csv_file.flush()
    self.rows.append(row)

  def series(self) -> dict:
    """The probes.csv written so far, rows kept on resume included, as ``read_probes``
    reads it back (name -> [T] float64, 't' included), from memory."""
    return _table(["t"] + self.names, self.rows)

  def snapshot(self, t: float, step: int, arrays: dict) -> None:
    """Writes the next snapshot file (arrays: FIELDS, see snapshot_arrays), then the index."""
    path = snapshot_path(self.dir, len(self.snapshots))
    with h5py.File(path + ".tmp", "w") as f:
      f.attrs["time"], f.attrs["step"] = t, step
      for name in FIELDS:
        f.create_dataset(name, data=np.asarray(arrays[name]))
      n = f["position"].shape[0]
      # Xdmf3 makes no cells of a Polyvertex topology without its connectivity: the
      # particles would be points that ParaView does not draw
      f.create_dataset("vertices", data=np.arange(n, dtype=np.int32))
    os.replace(path + ".tmp", path)
    self.snapshots.append((t, n))
    _write_index(self.dir, self.snapshots, self.dim)

  def close(self) -> None:
    if not self._csv_file.closed:
      self._csv_file.close()


# the same datasets under the names DualSPHysics' PartVTK gives them (Idp, Vel, Rhop,
# Press), so that a ParaView state or filter written for its output finds them; Idp is
# the particle's index, which stays its id (particles are never reordered)
DUALSPHYSICS_NAMES = {"Vel": "velocity", "Rhop": "density", "Press": "pressure",
                      "Idp": "vertices"}
# XDMF's NumberType and Precision of each scalar dataset of a snapshot
_XDMF_TYPE = {"density": ("Float", 8), "pressure": ("Float", 8), "phase": ("Char", 1),
              "kind": ("Char", 1), "vertices": ("Int", 4)}


def xdmf_text(snapshots, dim: int) -> str:
  """The XDMF 3 index of snapshots [(time, particles)], one Polyvertex grid each; its
  arrays under this package's names and DualSPHysics' (DUALSPHYSICS_NAMES)."""
  geom = "XY" if dim == 2 else "XYZ"
  grids = []
  for k, (t, n) in enumerate(snapshots):
    p = f"{SNAPSHOTS}/part_{k:06d}.h5:"
    vectors = ["velocity"] + [a for a, src in DUALSPHYSICS_NAMES.items() if src == "velocity"]
    scalars = [(name, name) for name in ("density", "pressure", "phase", "kind")]
    scalars += [(a, src) for a, src in DUALSPHYSICS_NAMES.items() if src != "velocity"]
    attrs = [f'<Attribute Name="{name}" AttributeType="Vector" Center="Node">'
             f'<DataItem Dimensions="{n} {dim}" NumberType="Float" Precision="8" '
             f'Format="HDF">{p}/velocity</DataItem></Attribute>' for name in vectors]
    for name, data in scalars:
      typ, prec = _XDMF_TYPE[data]
      attrs.append(f'<Attribute Name="{name}" AttributeType="Scalar" Center="Node">'
                   f'<DataItem Dimensions="{n}" NumberType="{typ}" Precision="{prec}" '
                   f'Format="HDF">{p}/{data}</DataItem></Attribute>')
    grids.append(
        f'<Grid Name="t{k:06d}" GridType="Uniform"><Time Value="{t!r}"/>'
        f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}" NodesPerElement="1">'
        f'<DataItem Dimensions="{n}" NumberType="Int" Precision="4" Format="HDF">'
        f'{p}/vertices</DataItem></Topology>'
        f'<Geometry GeometryType="{geom}"><DataItem Dimensions="{n} {dim}" '
        f'NumberType="Float" Precision="8" Format="HDF">{p}/position</DataItem></Geometry>'
        + "".join(attrs) + "</Grid>")
  return ('<?xml version="1.0" ?>\n<Xdmf Version="3.0"><Domain>'
          '<Grid Name="particles" GridType="Collection" CollectionType="Temporal">\n'
          + "\n".join(grids) + "\n</Grid></Domain></Xdmf>\n")


def _write_index(run_dir: str, snapshots, dim: int) -> None:
  """results.xdmf for snapshots [(time, particles)]; none without snapshots."""
  path = os.path.join(run_dir, INDEX)
  if snapshots:
    _atomic_write(path, xdmf_text(snapshots, dim))
  elif os.path.exists(path):
    os.remove(path)


def _atomic_write(path: str, text: str) -> None:
  """path holds text, whole: written to path.tmp, closed, renamed."""
  with open(path + ".tmp", "w", newline="") as f:
    f.write(text)
  os.replace(path + ".tmp", path)


def _csv_line(cells) -> str:
  buf = io.StringIO()
  csv.writer(buf, lineterminator="\n").writerow(cells)
  return buf.getvalue()


def _remove_stale(run_dir: str, keep: int) -> None:
  """Removes the snapshot files from number ``keep`` on and every temporary file."""
  for k, path in snapshot_files(run_dir):
    if k >= keep:
      os.remove(path)
  stale = glob.glob(os.path.join(run_dir, SNAPSHOTS, "*.tmp"))
  stale += [os.path.join(run_dir, n + ".tmp")
            for n in (PROBES, CONFIG, PROVENANCE, INDEX, SUMMARY, CHECKPOINT)]
  for path in stale:
    if os.path.exists(path):
      os.remove(path)


def _remove_derived(run_dir: str) -> None:
  """What was read from the run as it stood (a --force over it, or the part a resume
  continues): its summary.json (which would call the run "completed", of its earlier
  t_end, until this one ends, and after a kill), measure.csv (read from snapshots a
  resume may cut back and write again) and the figures of ``plot`` (the .png files in
  figures/; nothing else there)."""
  derived = [os.path.join(run_dir, n) for n in (SUMMARY, MEASURE)]
  derived += glob.glob(os.path.join(run_dir, FIGURES, "*.png"))
  for path in derived:
    if os.path.isfile(path):
      os.remove(path)


def _start(out_dir: str, names: list, config_toml: str) -> list:
  """A fresh run's files: provenance, config, the probes.csv header; no snapshot. What
  an earlier run in the directory (--force) left that was read from it goes
  (``_remove_derived``)."""
  os.makedirs(os.path.join(out_dir, SNAPSHOTS), exist_ok=True)
  _write_index(out_dir, [], 0)                 # first the index, then what it names
  _remove_stale(out_dir, 0)
  _remove_derived(out_dir)
  _atomic_write(os.path.join(out_dir, PROVENANCE), json.dumps(provenance(), indent=2))
  _atomic_write(os.path.join(out_dir, CONFIG), config_toml)
  _atomic_write(os.path.join(out_dir, PROBES), _csv_line(["t"] + names))
  return []


def _cut_back(run_dir: str, names: list, config_toml: str, dim: int, rows: int,
              n_snapshots: int, t_last: float | None = None) -> list:
  """Cuts a run's files back to a checkpoint's rows and snapshots; returns the kept
  snapshots' (time, particles) and probe rows. Checks first, then changes, the index before the files
  it names: a kill in between leaves files that a second resume cuts back the same way."""
  path = os.path.join(run_dir, PROBES)
  try:
    with open(path, newline="") as f:
      lines = f.read().splitlines(keepends=True)
  except OSError as err:
    raise RunFilesError(f"cannot read {path}: {err}") from None
  header = ["t"] + names
  if not lines or _cells(lines[0]) != header:
    raise RunFilesError(f"{path}: its header is not {','.join(header)}")
  body = _whole_rows(lines[1:1 + rows], len(header))
  if len(body) < rows:
    raise RunFilesError(f"{path} holds {len(body)} complete rows, the checkpoint {rows}")
  times = [float(_cells(line)[0]) for line in body]
  back = next((k for k in range(1, len(times)) if times[k] <= times[k - 1]), None)
  if back is not None:
    raise RunFilesError(f"{path}: its t column does not increase at row {back + 1} (t = "
                        f"{times[back]:.9g} s after {times[back - 1]:.9g} s): the file was "
                        "changed after the run wrote it")
  if t_last is not None and times and abs(times[-1] - t_last) > 1e-5 * max(1.0, t_last):
    raise RunFilesError(f"{path}: its row {rows} is at t = {times[-1]:.9g} s, the "
                        f"checkpoint's instant {t_last:.9g} s: rows were added or removed "
                        "after the run wrote them")
  present = {k for k, _ in snapshot_files(run_dir)}
  held = next(k for k in range(len(present) + 1) if k not in present)
  if held < n_snapshots:
    raise RunFilesError(f"{os.path.join(run_dir, SNAPSHOTS)} holds {held} snapshots, "
                        f"the checkpoint {n_snapshots}")
  kept = []
  for k in range(n_snapshots):
    try:
      with h5py.File(snapshot_path(run_dir, k), "r") as f:
        kept.append((float(f.attrs["time"]), int(f["position"].shape[0])))
    except (OSError, KeyError) as err:
      raise RunFilesError(f"{snapshot_path(run_dir, k)} cannot be read: "
                          f"{' '.join(str(err).split())}") from None
  _write_index(run_dir, kept, dim)
  _remove_stale(run_dir, n_snapshots)
  _remove_derived(run_dir)
  _atomic_write(path, "".join([lines[0]] + body))
  _atomic_write(os.path.join(run_dir, CONFIG), config_toml)
  return kept, [[float(c) for c in _cells(line)] for line in body]


def _cells(line: str) -> list:
  return next(csv.reader([line.rstrip("\r\n")]), [])


def _whole_rows(lines, width: int) -> list:
  """The leading lines written whole: a newline, all columns, all numbers."""
  whole = []
  for line in lines:
    cells = _cells(line)
    if not line.endswith("\n") or len(cells) != width:
      break
    try:
      [float(c) for c in cells]
    except ValueError:
      break
    whole.append(line)
  return whole


def snapshot_arrays(state, physics, density=None, pressure=None) -> dict:
  """Host copies (float64) of what a snapshot holds. density, pressure [N]: the values
  to write (the run's: rhs.wall_values, the walls' as their wall model has them); by
  default the state's density and its equation of state's pressure."""
  if pressure is None:
    from sph2p_jax.physics.eos import particle_fields
    pressure = particle_fields(state, physics).pressure
  density = state.density if density is None else density
  return {"position": np.asarray(state.position, np.float64),
          "velocity": np.asarray(state.velocity, np.float64),
          "density": np.asarray(density, np.float64),
          "pressure": np.asarray(pressure, np.float64),
          "phase": np.asarray(state.phase, np.int8), "kind": np.asarray(state.kind, np.int8)}


def write_summary(out_dir: str, summary: dict) -> None:
  _atomic_write(os.path.join(out_dir, SUMMARY), json.dumps(summary, indent=2, default=float))


def read_summary(run_dir: str) -> dict | None:
  """A run's summary.json (its status, steps, cost; None before the run ends)."""
  path = os.path.join(run_dir, SUMMARY)
  if not os.path.exists(path):
    return None
  with open(path) as f:
    return json.load(f)


def require_run_dir(run_dir: str) -> None:
  """Raises FileNotFoundError (one line) unless run_dir holds a run's probes.csv."""
  if not os.path.isfile(os.path.join(run_dir, PROBES)):
    raise FileNotFoundError(f"{run_dir} holds no {PROBES}: is it a run directory?")


def read_probes(run_dir: str) -> dict:
  """probes.csv back as name -> [T] float64 ('t' included), whole rows only."""
  require_run_dir(run_dir)
  return read_table(os.path.join(run_dir, PROBES))


def read_table(path: str) -> dict:
  """A CSV of probe series (probes.csv, measure.csv) back as name -> [T] float64, whole
  rows only."""
  with open(path, newline="") as f:
    lines = f.read().splitlines(keepends=True)
  names = _cells(lines[0])
  return _table(names, [[float(c) for c in _cells(line)]
                        for line in _whole_rows(lines[1:], len(names))])


def write_table(path: str, table: dict) -> None:
  """name -> [T] series as a CSV (its first name first), written whole through a
  temporary file: a reader finds the old file or the new one."""
  names = list(table)
  lines = [",".join(names)] + [",".join(repr(float(table[n][i])) for n in names)
                               for i in range(len(table[names[0]]))]
  _atomic_write(path, "\n".join(lines) + "\n")


def _table(names: list, rows: list) -> dict:
  table = np.asarray(rows, np.float64).reshape(len(rows), len(names))
  return {name: table[:, i] for i, name in enumerate(names)}


def read_snapshot(path: str) -> dict:
  """One snapshot file back: time, step and the FIELDS arrays in their own dtypes."""
  with h5py.File(path, "r") as f:
    return {"time": float(f.attrs["time"]), "step": int(f.attrs["step"]),
            **{n: f[n][()] for n in FIELDS}}


def read_run(run_dir: str) -> dict:
  """A run back from its directory: probes (t and series), snapshots (by time),
  config (TOML text), provenance, summary (None before the run ends)."""
  probes = read_probes(run_dir)
  snaps = [read_snapshot(path) for _, path in snapshot_files(run_dir)]
  with open(os.path.join(run_dir, CONFIG)) as f:
    config = f.read()
  with open(os.path.join(run_dir, PROVENANCE)) as f:
    prov = json.load(f)
  return {"probes": probes, "snapshots": snaps, "config": config, "provenance": prov,
          "summary": read_summary(run_dir)}
