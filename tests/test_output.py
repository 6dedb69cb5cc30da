"""RunWriter / read_run round trip, the files and the XDMF index, the summary and
provenance. (Killed runs: tests/test_crash_output.py and tests/test_resume.py.)"""
from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from sph2p_jax.io import output

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NAMES = ["P", "H1", "front"]
CONFIG = '[scene]\ndp = 0.05\ntank = [3.22, 1.0]\nname = "quote \\" and ünïcode"\n'


def _arrays(rng, n, dim):
  return {"position": rng.random((n, dim)), "velocity": rng.normal(size=(n, dim)),
          "density": 1000.0 + rng.random(n), "pressure": rng.normal(size=n) * 1e3,
          "phase": rng.integers(0, 2, n).astype(np.int8),
          "kind": rng.integers(0, 2, n).astype(np.int8)}


@pytest.fixture(scope="module")
def written(tmp_path_factory):
  """A run directory written by RunWriter: 4 probe rows, 3 snapshots (2-D)."""
  d = str(tmp_path_factory.mktemp("run") / "out")
  rng = np.random.default_rng(1)
  rows = [(0.01 * (k + 1), {"P": rng.normal() * 1e3, "H1": rng.random(),
                            "front": 1.2 + 0.1 * k}) for k in range(4)]
  snaps = [(0.0, 0, _arrays(rng, 7, 2)), (0.02, 55, _arrays(rng, 7, 2)),
           (0.04, 111, _arrays(rng, 7, 2))]
  w = output.RunWriter(d, NAMES, CONFIG, 2)
  w.snapshot(*snaps[0])
  for k, (t, v) in enumerate(rows):
    w.probe_row(t, v)
    if k in (1, 3):
      w.snapshot(*snaps[1 + k // 2])
  w.close()
  w.close()                     # closing twice is harmless
  return d, rows, snaps


def test_files_written(written):
  d, _, _ = written
  for name in ("config.toml", "provenance.json", "probes.csv", "results.xdmf"):
    assert os.path.isfile(os.path.join(d, name)), name
  assert sorted(os.listdir(os.path.join(d, "snapshots"))) == [
      "part_000000.h5", "part_000001.h5", "part_000002.h5"]
  assert not [n for n in os.listdir(d) if n.endswith(".tmp")]
  with open(os.path.join(d, "config.toml")) as f:
    assert f.read() == CONFIG


def test_probes_csv_lines_end_in_a_bare_newline(written):
  d, rows, _ = written
  with open(os.path.join(d, "probes.csv"), "rb") as f:
    data = f.read()
  assert b"\r" not in data
  assert data.count(b"\n") == 1 + len(rows) and data.endswith(b"\n")
  assert data.split(b"\n")[0] == b"t,P,H1,front"


def test_snapshot_files_open_without_flags(written):
  d, _, snaps = written
  for k, (t, step, arrays) in enumerate(snaps):
    with h5py.File(output.snapshot_path(d, k), "r") as f:
      assert (f.attrs["time"], f.attrs["step"]) == (t, step)
      assert set(f) == {*output.FIELDS, "vertices"}
      np.testing.assert_array_equal(f["vertices"][()], np.arange(7))
      for name in output.FIELDS:
        np.testing.assert_array_equal(f[name][()], arrays[name])


def test_probes_csv_rows(written):
  d, rows, _ = written
  with open(os.path.join(d, "probes.csv")) as f:
    table = list(csv.reader(f))
  assert table[0] == ["t"] + NAMES
  assert len(table) == 1 + len(rows)
  for line, (t, v) in zip(table[1:], rows):
    assert [float(x) for x in line] == [t] + [v[n] for n in NAMES]   # repr: exact


def test_read_run_gives_back_probes_and_snapshots(written):
  d, rows, snaps = written
  run = output.read_run(d)
  assert set(run["probes"]) == {"t", *NAMES}
  np.testing.assert_array_equal(run["probes"]["t"], [t for t, _ in rows])
  for n in NAMES:
    np.testing.assert_array_equal(run["probes"][n], [v[n] for _, v in rows])
  assert len(run["snapshots"]) == len(snaps)
  for got, (t, step, arrays) in zip(run["snapshots"], snaps):
    assert got["time"] == t and got["step"] == step
    for name in output.FIELDS:
      np.testing.assert_array_equal(got[name], arrays[name])
      assert got[name].dtype == arrays[name].dtype, name
  assert run["config"] == CONFIG
  assert run["provenance"]["package"] == "sph2p_jax"
  assert run["summary"] is None


def test_xdmf_is_valid_with_one_grid_per_snapshot(written):
  d, _, snaps = written
  root = ET.parse(os.path.join(d, "results.xdmf")).getroot()
  assert root.tag == "Xdmf"
  collection = root.find("Domain/Grid")
  assert collection.get("GridType") == "Collection"
  assert collection.get("CollectionType") == "Temporal"
  grids = collection.findall("Grid")
  assert len(grids) == len(snaps)
  assert [float(g.find("Time").get("Value")) for g in grids] == [t for t, _, _ in snaps]
  for k, g in enumerate(grids):
    assert g.find("Topology").get("NumberOfElements") == "7"
    assert g.find("Geometry").get("GeometryType") == "XY"
    items = g.findall(".//DataItem")
    assert len(items) == 1 + 1 + 5 + 4     # topology, geometry, 5 attributes, 4 aliases
    assert g.find("Topology/DataItem").text.endswith(":/vertices")
    for item in items:
      file, path = item.text.split(":")
      assert file == f"snapshots/part_{k:06d}.h5"   # relative to the index
      with h5py.File(os.path.join(d, file), "r") as f:
        ds = f[path]
        assert tuple(int(x) for x in item.get("Dimensions").split()) == ds.shape
        assert int(item.get("Precision")) == ds.dtype.itemsize, path
        kind = {"f8": "Float", "i4": "Int", "i1": "Char"}[ds.dtype.str[1:]]
        assert item.get("NumberType") == kind, path
    names = {a.get("Name"): a.find("DataItem").text.split(":")[1] for a in g.findall("Attribute")}
    assert set(names) == {"velocity", "density", "pressure", "phase", "kind", "Vel", "Rhop",
                          "Press", "Idp"}
    # DualSPHysics' names are the same datasets (no copy)
    assert {k: names[k] for k in output.DUALSPHYSICS_NAMES} == {
        "Vel": "/velocity", "Rhop": "/density", "Press": "/pressure", "Idp": "/vertices"}


def test_xdmf_3d_geometry(tmp_path):
  w = output.RunWriter(str(tmp_path), [], "", 3)
  w.snapshot(0.5, 3, _arrays(np.random.default_rng(0), 4, 3))
  w.close()
  root = ET.parse(tmp_path / "results.xdmf").getroot()
  grid = root.find("Domain/Grid/Grid")
  assert grid.find("Geometry").get("GeometryType") == "XYZ"
  assert grid.find("Geometry/DataItem").get("Dimensions") == "4 3"
  run = output.read_run(str(tmp_path))
  assert set(run["probes"]) == {"t"} and run["probes"]["t"].size == 0
  assert run["snapshots"][0]["position"].shape == (4, 3)


def test_read_run_while_the_writer_is_open(tmp_path):
  w = output.RunWriter(str(tmp_path), ["P"], "", 2)
  try:
    w.probe_row(0.1, {"P": 1.5})
    w.snapshot(0.1, 9, _arrays(np.random.default_rng(2), 3, 2))
    run = output.read_run(str(tmp_path))
    np.testing.assert_array_equal(run["probes"]["P"], [1.5])
    assert len(run["snapshots"]) == 1 and run["snapshots"][0]["step"] == 9
  finally:
    w.close()


def test_a_killed_writer_keeps_completed_rows_and_snapshots(tmp_path):
  """The process dies (os._exit, no close): every flushed row and snapshot stays readable."""
  d = str(tmp_path / "killed")
  code = textwrap.dedent(f"""
      import os, numpy as np
      from sph2p_jax.io import output
      w = output.RunWriter({d!r}, ["P"], "", 2)
      z = np.zeros((5, 2)); s = np.zeros(5); i = np.zeros(5, np.int8)
      arrays = dict(position=z, velocity=z, density=s, pressure=s, phase=i, kind=i)
      for k in range(3):
        w.probe_row(0.1 * (k + 1), {{"P": float(k)}})
        w.snapshot(0.1 * (k + 1), k, arrays)
      os._exit(0)
  """)
  env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""),
             JAX_PLATFORMS="cpu")
  proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                        env=env, timeout=120)
  assert proc.returncode == 0, proc.stderr
  run = output.read_run(d)
  np.testing.assert_array_equal(run["probes"]["P"], [0.0, 1.0, 2.0])
  assert [s["step"] for s in run["snapshots"]] == [0, 1, 2]
  with open(os.path.join(d, "probes.csv")) as f:
    assert len(f.read().splitlines()) == 4
  grids = ET.parse(os.path.join(d, "results.xdmf")).getroot().findall("Domain/Grid/Grid")
  assert len(grids) == 3
  for k in range(3):
    h5py.File(output.snapshot_path(d, k), "r").close()


def test_a_new_run_over_an_old_one_starts_without_its_snapshots(tmp_path):
  d = str(tmp_path)
  w = output.RunWriter(d, ["P"], "", 2)
  for k in range(3):
    w.snapshot(0.1 * k, k, _arrays(np.random.default_rng(k), 4, 2))
  w.close()
  # what was read from the old run: its summary (which said "completed" while the new
  # one ran, and after a kill), measure.csv, plot's figures; a file of the user's stays
  output.write_summary(d, {"status": "completed", "t_end_s": 0.2})
  (tmp_path / "measure.csv").write_text("t,P\n")
  (tmp_path / "figures").mkdir()
  (tmp_path / "figures" / "pressure.png").write_bytes(b"png")
  (tmp_path / "figures" / "notes.txt").write_text("mine")
  w = output.RunWriter(d, ["P"], "", 2)          # what run --force does
  assert not os.path.exists(tmp_path / "summary.json")
  w.probe_row(0.1, {"P": 2.0})
  w.close()
  assert output.snapshot_files(d) == [] and not os.path.exists(tmp_path / "results.xdmf")
  assert not os.path.exists(tmp_path / "measure.csv")
  assert os.listdir(tmp_path / "figures") == ["notes.txt"]
  run = output.read_run(d)
  assert run["snapshots"] == [] and run["probes"]["P"].tolist() == [2.0]


def test_read_run_of_a_directory_without_results(tmp_path):
  with pytest.raises(FileNotFoundError, match="holds no probes.csv: is it a run directory"):
    output.read_run(str(tmp_path))


def test_write_summary_is_json_with_numpy_numbers(tmp_path, written):
  summary = {"steps": 12, "run_s": np.float32(0.5), "rate": np.float64(2.5),
             "particles": {"total": 3}}
  output.write_summary(str(tmp_path), summary)
  with open(tmp_path / "summary.json") as f:
    back = json.load(f)
  assert back == {"steps": 12, "run_s": 0.5, "rate": 2.5, "particles": {"total": 3}}
  assert not os.path.exists(tmp_path / "summary.json.tmp")


def test_snapshot_arrays_are_host_float64_and_int8():
  from sph2p_jax.physics import eos
  from sph2p_jax.physics.params import make_physics
  from sph2p_jax.physics.state import make_state
  phys = make_physics(dim=2, dp=0.05, gravity=[0.0, -9.81], water_depth=0.5,
                      two_phase=False, h_factor=1.5, wall_model="mirror")
  rho = np.array([1000.0, 1001.0, 999.0, 1002.0])
  state = make_state(np.zeros((4, 2)), np.ones((4, 2)), rho, np.ones(4), np.zeros(4),
                     np.array([0, 0, 1, 1]))
  arrays = output.snapshot_arrays(state, phys)
  assert set(arrays) == set(output.FIELDS)
  for name in ("position", "velocity", "density", "pressure"):
    assert arrays[name].dtype == np.float64, name
  assert arrays["phase"].dtype == np.int8 and arrays["kind"].dtype == np.int8
  # walls (kind 1) take the water EOS with density floored at rho0
  expected = np.asarray(eos.tait_pressure(np.array([1000.0, 1001.0, 1000.0, 1002.0]),
                                          1000.0, float(phys.B), 7.0))
  np.testing.assert_allclose(arrays["pressure"], expected, rtol=1e-4, atol=1e-2)


def test_provenance_fields():
  prov = output.provenance()
  assert prov["package"] == "sph2p_jax"
  assert re.fullmatch(r"\d+\.\d+\.\d+.*", prov["version"])
  assert prov["jax"] and prov["device"]


def test_the_source_hash_follows_every_edit_and_not_the_bytecode(tmp_path):
  """provenance's source_sha256: the package's files by path and bytes, so an
  uncommitted edit (which the git commit does not show) changes it; __pycache__ not."""
  import shutil
  pkg = os.path.dirname(os.path.dirname(os.path.abspath(output.__file__)))
  copy = tmp_path / "pkg"
  shutil.copytree(pkg, copy, ignore=shutil.ignore_patterns("__pycache__"))
  assert output.source_sha256(str(copy)) == output.source_sha256()
  assert output.provenance()["source_sha256"] == output.source_sha256()
  before = output.source_sha256(str(copy))
  (copy / "io" / "__pycache__").mkdir(exist_ok=True)
  (copy / "io" / "__pycache__" / "output.cpython-311.pyc").write_bytes(b"\0" * 8)
  assert output.source_sha256(str(copy)) == before
  metrics = copy / "measure" / "metrics.py"
  metrics.write_text(metrics.read_text() + "\n# an edit\n")
  edited = output.source_sha256(str(copy))
  assert edited != before
  metrics.rename(copy / "measure" / "metrics2.py")          # the same bytes, another path
  assert output.source_sha256(str(copy)) not in (before, edited)


def test_provenance_git_commit_is_none_when_git_fails(monkeypatch):
  def failed(*args, **kwargs):
    return subprocess.CompletedProcess(args[0], 128, stdout="HEAD\n",
                                       stderr="fatal: ambiguous argument 'HEAD'\n")
  monkeypatch.setattr(output.subprocess, "run", failed)
  assert output.provenance()["git_commit"] is None


def test_series_in_memory_is_what_probes_csv_reads_back_also_on_resume(tmp_path):
  """RunWriter.series (the summary's metrics read it) equals read_probes of the file,
  before and after a resume that cut the file back to a checkpoint's rows."""
  d = str(tmp_path)
  rng = np.random.default_rng(3)
  w = output.RunWriter(d, ["P"], "", 2)
  for k in range(5):
    w.probe_row(0.01 * (k + 1), {"P": np.float32(rng.normal() * 1e3)})
  w.close()
  for name, values in output.read_probes(d).items():
    assert np.array_equal(w.series()[name], values)
  w = output.RunWriter(d, ["P"], "", 2, resume=(3, 0))       # a checkpoint at row 3
  assert len(w.series()["t"]) == 3
  w.probe_row(0.04, {"P": 1.5})
  w.close()
  back = output.read_probes(d)
  assert len(back["t"]) == 4 and back["P"][-1] == 1.5
  for name, values in back.items():
    assert np.array_equal(w.series()[name], values)
