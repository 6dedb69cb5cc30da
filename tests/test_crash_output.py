"""Output that every client opens after kill -9: a real run killed at random moments.

One single-phase Zhou run (dp = 0.06, 662 particles, float64, a snapshot at every output
instant, a checkpoint every 0.05 s) is sent SIGKILL at three random moments (seeded),
continued with `run --resume` after each kill, and at last resumed to its end. What each
kill left is kept aside and checked: every file opens as it is (plain
``h5py.File(path, "r")``, tomllib, json, the XML parser, and ParaView's Xdmf3 reader under
pvpython), every snapshot the index names exists with the rows the index says, times
increase, probes.csv holds whole rows, and all of it equals, bit for bit, what the
finished run wrote for the same instants.
"""
from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from helpers import paraview_check
from sph2p_jax.io import checkpoint, config, output

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "configs", "zhou1999_single_phase.toml")
EVERY = 0.005
# the files, not the physics: u_max 0 (c = 10 sqrt(gL), the earlier default) halves the steps
BASE = ["scene.dp=0.06", "numerics.precision=float64", f"output.every={EVERY}",
        f"output.snapshot_every={EVERY}", "output.checkpoint_every=0.05", "physics.u_max=0"]
PARTICLES = config.estimate_particles(config.load_scene(SCENE, BASE))   # 662 at dp = 0.06
# ParaView's arrays, sorted: this package's names and DualSPHysics' (output.DUALSPHYSICS_NAMES)
ARRAYS = ["Idp", "Press", "Rhop", "Vel", "density", "kind", "phase", "pressure", "velocity"]
KILLS = 3


def _env():
  env = dict(os.environ)
  env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
  env["JAX_PLATFORMS"] = "cpu"
  return env


def _cli(*args):
  return [sys.executable, "-m", "sph2p_jax", "run", *args, "--no-progress"]


def _checkpoint_rows(d) -> int:
  """next_output of DIR/checkpoint.h5; 0 while there is none."""
  try:
    return checkpoint.load(checkpoint.path_in(d))["next_output"]
  except checkpoint.CheckpointError:
    return 0


def _kill_after_a_new_checkpoint(args, d, delay, timeout=300):
  """Starts the run; once it has written a checkpoint beyond the one it started from
  (so that it can be resumed, and is past its cut-back), waits ``delay`` s, SIGKILLs it."""
  before = _checkpoint_rows(d)
  proc = subprocess.Popen(args, cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True)
  try:
    t0 = time.monotonic()
    while _checkpoint_rows(d) <= before:
      assert proc.poll() is None, f"the run ended before it was killed: {proc.stderr.read()}"
      assert time.monotonic() - t0 < timeout, "no new checkpoint"
      time.sleep(0.01)
    time.sleep(delay)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read()
  finally:
    if proc.poll() is None:
      proc.kill()
      proc.wait()


@pytest.fixture(scope="module")
def crashed(tmp_path_factory):
  """(the run's directory, the directories each kill left, copied as they were)."""
  rng = np.random.default_rng(14)
  base = tmp_path_factory.mktemp("crash")
  d = str(base / "run")
  first = _cli(SCENE, "--out", d, *[a for o in BASE + ["time.t_end=5.0"]
                                    for a in ("--set", o)])
  kept = []
  for i in range(KILLS):
    args = first if i == 0 else _cli("--resume", d)
    _kill_after_a_new_checkpoint(args, d, float(rng.uniform(0.0, 0.5)))
    kept.append(str(base / f"kill{i}"))
    shutil.copytree(d, kept[-1])
  # the end: past every instant a kill left, so that each can be compared
  rows = max(len(output.read_probes(k)["t"]) for k in kept)
  t_end = round(EVERY * (rows + 2), 9)
  proc = subprocess.run(_cli("--resume", d, "--set", f"time.t_end={t_end}"), cwd=ROOT,
                        env=_env(), capture_output=True, text=True, timeout=300)
  assert proc.returncode == 0, proc.stderr[-3000:]
  return d, kept


def _index(d) -> list:
  """(time, file, {path in the file: Dimensions}) of each grid of DIR/results.xdmf."""
  grids = []
  for g in ET.parse(os.path.join(d, "results.xdmf")).getroot().findall("Domain/Grid/Grid"):
    items = {}
    for item in g.iter("DataItem"):
      file, path = item.text.strip().split(":", 1)
      items[(file, path)] = tuple(int(x) for x in item.get("Dimensions").split())
    [file] = {f for f, _ in items}
    grids.append((float(g.find("Time").get("Value")), file,
                  {p: dims for (_, p), dims in items.items()}))
  return grids


def _whole_lines(d) -> list:
  with open(os.path.join(d, "probes.csv"), newline="") as f:
    text = f.read()
  assert "\r" not in text
  lines = text.split("\n")
  return lines[:-1]                      # the last is empty, or a row the kill cut short


def test_every_file_a_kill_left_opens_as_it_is(crashed):
  _, kept = crashed
  for k in kept:
    with open(os.path.join(k, "config.toml"), "rb") as f:
      assert tomllib.load(f)["scene"]["dp"] == 0.06
    with open(os.path.join(k, "provenance.json")) as f:
      assert json.load(f)["package"] == "sph2p_jax"
    assert checkpoint.load(checkpoint.path_in(k))["next_output"] > 0
    lines = _whole_lines(k)
    assert lines[0] == "t,P,P_D90,P2,P006,P030,P060,H1,S1,runup,front"
    for i, line in enumerate(lines[1:]):
      cells = next(csv.reader([line]))
      assert len(cells) == len(lines[0].split(",")) and \
          float(cells[0]) == pytest.approx(EVERY * (i + 1), abs=1e-9)
    files = output.snapshot_files(k)
    assert [n for n, _ in files] == list(range(len(files)))
    index = _index(k)
    # the index names the files written, all but (a kill between the two) the last one
    assert len(files) - 1 <= len(index) <= len(files)
    assert len(lines) - 1 <= len(files) <= len(lines)          # t = 0, then one a row
    times = [t for t, _, _ in index]
    assert np.all(np.diff(times) > 0) and times[0] == 0.0
    for n, (t, file, items) in enumerate(index):
      assert file == f"snapshots/part_{n:06d}.h5"
      with h5py.File(os.path.join(k, file), "r") as f:   # closed: no SWMR, no h5clear
        assert f.attrs["time"] == t
        for path, dims in items.items():
          assert f[path].shape == dims and dims[0] == PARTICLES, (k, file, path)
    for _, path in files[len(index):]:                       # one the index does not name yet
      h5py.File(path, "r").close()


def test_what_a_kill_left_is_what_the_run_wrote(crashed):
  d, kept = crashed
  final_lines = _whole_lines(d)
  final = dict(output.snapshot_files(d))
  for k in kept:
    lines = _whole_lines(k)
    assert lines == final_lines[:len(lines)]                 # every bit of every value
    for n, path in output.snapshot_files(k):
      got, ref = output.read_snapshot(path), output.read_snapshot(final[n])
      assert got["time"] == ref["time"] and got["step"] == ref["step"]
      for name in output.FIELDS:
        np.testing.assert_array_equal(got[name], ref[name], err_msg=f"{k} {n} {name}")


def test_the_finished_run_is_whole(crashed):
  d, _ = crashed
  run = output.read_run(d)
  assert run["summary"]["status"] == "completed"
  assert len(run["summary"]["resumed_from_t"]) == KILLS
  n = run["probes"]["t"].size
  np.testing.assert_allclose(run["probes"]["t"], EVERY * np.arange(1, n + 1), atol=1e-9)
  assert [s["time"] for s in run["snapshots"]] == [t for t, _, _ in _index(d)]
  assert len(run["snapshots"]) == n + 1
  assert not [f for f in os.listdir(os.path.join(d, "snapshots")) if f.endswith(".tmp")]


def test_paraview_reads_every_kill_and_the_resumed_run(crashed):
  d, kept = crashed
  seen = paraview_check(*kept, d)
  for k, view in zip(kept + [d], seen):
    index = _index(k)
    assert [s["time"] for s in view["steps"]] == pytest.approx([t for t, _, _ in index],
                                                               abs=0, rel=1e-15)
    for step, (_, file, _) in zip(view["steps"], index):
      assert step["points"] == step["cells"] == PARTICLES, (k, file)
      assert step["arrays"] == ARRAYS, (k, file)
      density = output.read_snapshot(os.path.join(k, file))["density"]
      assert step["density"] == [density.min(), density.max()], (k, file)
  resumed = output.read_run(d)["snapshots"]
  assert len(seen[-1]["steps"]) == len(resumed)
  assert {s["position"].shape[0] for s in resumed} == {PARTICLES}
