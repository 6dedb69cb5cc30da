"""Runs that survive: checkpoints, `run --resume`, and output that outlives a SIGKILL.

The trajectory tests run the Zhou scene at dp = 0.06 in float64 on the CPU:
  reference   one run to 0.06 s;
  interrupted the same run stopped by Ctrl-C (KeyboardInterrupt) at 0.025 s, leaving a
              checkpoint of 0.02 s, then resumed in-process to 0.06 s;
  killed      a real CLI run (to 1 s) sent SIGKILL after 8 probe rows, then resumed
              with `run --resume DIR --set time.t_end=0.06`.
Both resumed runs must equal the reference bit for bit (the checkpoint restores the
neighbour list as it was, so the same chunks take the same steps with the same sums).
"""
from __future__ import annotations

import contextlib
import csv
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from sph2p_jax import cli, run
from sph2p_jax.numerics import neighbours
from sph2p_jax.io import checkpoint, config, output

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "configs", "zhou1999_two_phase.toml")
# the files, not the physics: u_max 0 (c = 10 sqrt(gL), the earlier default) halves the steps
BASE = ["scene.dp=0.06", "numerics.precision=float64", "output.every=0.005", "physics.u_max=0"]
EVERY = 0.005
T_END = 0.06
N_ROWS = 12



@contextlib.contextmanager
def _killed_at_exit(proc):
  """SIGKILLs ``proc`` when the block ends (or fails) and reaps it."""
  try:
    yield proc
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
  finally:
    if proc.poll() is None:
      proc.kill()
      proc.wait()

def _cfg(*extra):
  return config.load_scene(SCENE, BASE + list(extra))


def _env():
  env = dict(os.environ)
  env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
  env["JAX_PLATFORMS"] = "cpu"
  env.setdefault("MPLBACKEND", "Agg")
  return env


def _cli(*args, timeout=600):
  return subprocess.run([sys.executable, "-m", "sph2p_jax", *args], cwd=ROOT, env=_env(),
                        capture_output=True, text=True, timeout=timeout)


def _csv_rows(d):
  with open(os.path.join(d, "probes.csv"), newline="") as f:
    return list(csv.reader(f))


def _snapshots(d):
  return {round(s["time"], 9): s for s in output.read_run(d)["snapshots"]}


# ---------------------------------------------------------------------------------------
# checkpoint.save / load


def _small_search(state, method):
  x = np.asarray(state.position)
  return neighbours.make_search(state.kind, x.min(0) - 0.05, x.max(0) + 0.05, 0.03, 0.01,
                                fmt="dense", method=method)


@pytest.mark.parametrize("method", ["cell_list", "all_pairs"])
def test_checkpoint_round_trip(tmp_path, method):
  from helpers import random_cloud
  from sph2p_jax.numerics import health
  st = random_cloud(n=200, seed=4)
  st = st.replace(velocity_prev=st.velocity * 0.5, density_prev=st.density + 1.0,
                  time=st.time + 0.125, step=st.step + 17, dt_prev=st.dt_prev + 1e-4)
  search = _small_search(st, method)
  nbrs = search.allocate(st.position, extra_capacity=3)
  hl = health.initial(0.125, st.density.dtype).replace(dt_first=np.float64(2e-5),
                                                       rebuilds=np.int32(41),
                                                       confined=np.int32(9))
  path = str(tmp_path / "checkpoint.h5")
  size = checkpoint.save(path, state=st, nbrs=nbrs, health=hl, next_output=7, snapshots=3,
                         config_toml="[time]\nt_end = 1.0\n", stats={"steps": 17},
                         search=search)
  assert size == os.path.getsize(path) > 0
  assert os.listdir(tmp_path) == ["checkpoint.h5"]               # no temporary left
  ck = checkpoint.load(path)
  assert (ck["next_output"], ck["snapshots"], ck["step"]) == (7, 3, 17)
  assert ck["time"] == 0.125 and ck["stats"] == {"steps": 17}
  assert ck["config"] == "[time]\nt_end = 1.0\n"
  back = checkpoint.to_state(ck)
  for name in checkpoint.STATE_FIELDS:
    a, b = np.asarray(getattr(st, name)), np.asarray(getattr(back, name))
    assert a.dtype == b.dtype and a.shape == b.shape, name
    np.testing.assert_array_equal(a, b, err_msg=name)
  assert float(checkpoint.to_health(ck).dt_first) == 2e-5
  assert int(checkpoint.to_health(ck).rebuilds) == 41
  assert int(checkpoint.to_health(ck).confined) == 9
  # a checkpoint written before the rebuild counter (or walls.confine's) loads with the
  # counter at 0
  import h5py
  with h5py.File(path, "r+") as f:
    del f["health"]["rebuilds"], f["health"]["confined"]
  old = checkpoint.to_health(checkpoint.load(path))
  assert (int(old.rebuilds), int(old.confined)) == (0, 0)
  nb = checkpoint.to_neighbours(ck, search)
  assert nb.max_occupancy == nbrs.max_occupancy
  assert nb.cell_list_capacity == nbrs.cell_list_capacity
  np.testing.assert_array_equal(np.asarray(nb.idx), np.asarray(nbrs.idx))
  np.testing.assert_array_equal(np.asarray(nb.reference_position),
                                np.asarray(nbrs.reference_position))
  # the restored list updates like the original one
  moved = st.position + 0.004
  np.testing.assert_array_equal(np.asarray(search.update(moved, nb).idx),
                                np.asarray(search.update(moved, nbrs).idx))


def test_checkpoint_load_errors(tmp_path):
  with pytest.raises(checkpoint.CheckpointError, match="does not exist"):
    checkpoint.load(str(tmp_path / "none.h5"))
  bad = tmp_path / "bad.h5"
  bad.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)
  with pytest.raises(checkpoint.CheckpointError, match="not a readable checkpoint"):
    checkpoint.load(str(bad))
  with h5py.File(tmp_path / "empty.h5", "w") as f:
    f.attrs["format_version"] = checkpoint.FORMAT_VERSION
  with pytest.raises(checkpoint.CheckpointError, match="not a readable checkpoint"):
    checkpoint.load(str(tmp_path / "empty.h5"))


# ---------------------------------------------------------------------------------------
# cutting back and continuing the files of a run (no simulation)


def _arrays(k, n=5):
  z = np.full((n, 2), float(k))
  s = np.full(n, float(k))
  i = np.zeros(n, np.int8)
  return dict(position=z, velocity=z, density=s, pressure=s, phase=i, kind=i)


def _write_run(d, rows, snaps, kill=False):
  """A run directory with `rows` probe rows and snapshots after rows `snaps`."""
  code = textwrap.dedent(f"""
      import os, signal, numpy as np
      from sph2p_jax.io import output
      w = output.RunWriter({d!r}, ["P"], "[time]\\n", 2)
      def arr(k):
        z = np.full((5, 2), float(k)); s = np.full(5, float(k)); i = np.zeros(5, np.int8)
        return dict(position=z, velocity=z, density=s, pressure=s, phase=i, kind=i)
      w.snapshot(0.0, 0, arr(0))
      for k in range(1, {rows} + 1):
        w.probe_row(0.1 * k, {{"P": float(k)}})
        if k in {list(snaps)!r}:
          w.snapshot(0.1 * k, k, arr(k))
      w._csv_file.write("0.7,1.2")           # a row cut short by the kill
      w._csv_file.flush()
      if {kill!r}:
        os.kill(os.getpid(), signal.SIGKILL)
      w.close()
  """)
  proc = subprocess.run([sys.executable, "-c", code], env=_env(), capture_output=True,
                        text=True, timeout=120)
  assert proc.returncode == (-signal.SIGKILL if kill else 0), proc.stderr


@pytest.mark.parametrize("kill", [False, True], ids=["closed", "killed"])
def test_writer_cuts_back_and_continues(tmp_path, kill):
  d = str(tmp_path / "run")
  _write_run(d, rows=6, snaps=(2, 4, 6), kill=kill)
  for _, path in output.snapshot_files(d):          # closed files, killed writer or not
    h5py.File(path, "r").close()
  w = output.RunWriter(d, ["P"], "[time]\nt_end = 2.0\n", 2, resume=(4, 3))
  try:
    assert w.snapshots == [(0.0, 5), (0.2, 5), (0.4, 5)]
    w.probe_row(0.5, {"P": 50.0})
    w.snapshot(0.5, 50, _arrays(50))
  finally:
    w.close()
  rows = _csv_rows(d)
  assert rows[0] == ["t", "P"]
  assert [[float(x) for x in r] for r in rows[1:]] == [
      [0.1, 1.0], [0.2, 2.0], [0.30000000000000004, 3.0], [0.4, 4.0], [0.5, 50.0]]
  back = output.read_run(d)
  np.testing.assert_array_equal(back["probes"]["P"], [1, 2, 3, 4, 50])
  assert [s["step"] for s in back["snapshots"]] == [0, 2, 4, 50]
  np.testing.assert_array_equal(back["snapshots"][-1]["density"], np.full(5, 50.0))
  assert back["config"] == "[time]\nt_end = 2.0\n"
  with open(os.path.join(d, "config.toml")) as f:
    assert f.read() == "[time]\nt_end = 2.0\n"
  grids = ET.parse(os.path.join(d, "results.xdmf")).getroot().findall("Domain/Grid/Grid")
  assert [g.get("Name") for g in grids] == ["t000000", "t000001", "t000002", "t000003"]
  assert [k for k, _ in output.snapshot_files(d)] == [0, 1, 2, 3]   # part 3 rewritten
  assert not [n for n in os.listdir(d) if n.endswith(".tmp")]


def test_writer_refuses_files_shorter_than_the_checkpoint(tmp_path):
  d = str(tmp_path / "run")
  _write_run(d, rows=3, snaps=(2,))
  with open(os.path.join(d, "probes.csv"), "rb") as f:
    before = f.read()
  with pytest.raises(output.RunFilesError, match="holds 3 complete rows, the checkpoint 5"):
    output.RunWriter(d, ["P"], "", 2, resume=(5, 2))
  with pytest.raises(output.RunFilesError, match="snapshots holds 2 snapshots, the "
                                                 "checkpoint 3"):
    output.RunWriter(d, ["P"], "", 2, resume=(3, 3))
  with open(os.path.join(d, "snapshots", "part_000001.h5"), "wb") as f:
    f.write(b"not HDF5")                                      # damaged by hand
  with pytest.raises(output.RunFilesError, match="part_000001.h5 cannot be read: "):
    output.RunWriter(d, ["P"], "", 2, resume=(3, 2))
  with open(os.path.join(d, "probes.csv"), "rb") as f:
    assert f.read() == before                                 # nothing changed
  assert len(output.snapshot_files(d)) == 2


# ---------------------------------------------------------------------------------------
# the trajectory: uninterrupted, interrupted by Ctrl-C and resumed


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
  d = str(tmp_path_factory.mktemp("reference") / "run")
  t0 = time.perf_counter()
  summary = run.run(_cfg(f"time.t_end={T_END}", "output.snapshot_every=0.01"), d,
                    progress=False)
  return d, summary, time.perf_counter() - t0


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory):
  """Ctrl-C at the probe row of t = 0.025 s; checkpoint_every = 0 (only on the way out)."""
  d = str(tmp_path_factory.mktemp("interrupted") / "run")
  real = output.RunWriter.probe_row

  def probe_row(self, t, values):
    if t > 0.0249:
      raise KeyboardInterrupt
    return real(self, t, values)

  with pytest.MonkeyPatch.context() as mp:
    mp.setattr(output.RunWriter, "probe_row", probe_row)
    with pytest.raises(KeyboardInterrupt):
      run.run(_cfg("time.t_end=1.0", "output.snapshot_every=0.01"), d, progress=False)
  with open(os.path.join(d, "summary.json")) as f:
    before = json.load(f)
  ck = checkpoint.load(checkpoint.path_in(d))
  summary = run.resume(d, [f"time.t_end={T_END}"], progress=False)
  return d, before, ck, summary


def test_interrupt_leaves_a_checkpoint_of_the_last_output_instant(interrupted):
  d, before, ck, summary = interrupted
  assert before["status"] == "interrupted"
  assert before["checkpoints"] == 1 and before["checkpoint"]["next_output"] == 4
  # the time reached, its last output instant, which metrics' cost is over (it was over
  # t_end: 1.0 s here, 50x short)
  assert before["t_reached_s"] == pytest.approx(0.02, abs=1e-12)
  assert summary["t_reached_s"] == pytest.approx(T_END, abs=1e-12)
  assert ck["time"] == pytest.approx(0.02, abs=1e-12)
  assert ck["next_output"] == 4 and ck["snapshots"] == 3        # t = 0, 0.01, 0.02
  assert ck["stats"]["steps"] == ck["step"] > 0
  assert ck["neighbours"]["max_occupancy"] > 0
  assert config.validate(__import__("tomllib").loads(ck["config"]))["time"]["t_end"] == 1.0
  assert ck["state"]["position"].dtype == np.float64


def test_resume_is_bit_identical_to_the_uninterrupted_run(reference, interrupted):
  ref_dir, ref_summary, _ = reference
  d, _, _, summary = interrupted
  assert summary["status"] == "completed"
  assert summary["resumed_from_t"] == [pytest.approx(0.02, abs=1e-12)]
  assert summary["steps"] == ref_summary["steps"]
  with open(os.path.join(ref_dir, "probes.csv"), "rb") as a, \
       open(os.path.join(d, "probes.csv"), "rb") as b:
    assert a.read() == b.read()                 # every probe value, to the last bit
  ref, got = _snapshots(ref_dir), _snapshots(d)
  assert sorted(got) == sorted(ref) == [0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06]
  for t, s in ref.items():
    assert got[t]["step"] == s["step"], t
    for name in output.FIELDS:
      np.testing.assert_array_equal(got[t][name], s[name], err_msg=f"{name} at t = {t}")
  a, b = output.read_run(ref_dir)["probes"], output.read_run(d)["probes"]
  assert set(a) == set(b)
  for name in a:
    np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_resumed_files_are_complete(interrupted):
  d, _, _, summary = interrupted
  grids = ET.parse(os.path.join(d, "results.xdmf")).getroot().findall("Domain/Grid/Grid")
  assert [g.get("Name") for g in grids] == [f"t{k:06d}" for k in range(7)]
  with open(os.path.join(d, "summary.json")) as f:
    on_disk = json.load(f)
  assert on_disk["status"] == "completed" and on_disk["steps"] == summary["steps"]
  assert summary["checkpoint"]["next_output"] == N_ROWS
  ck = checkpoint.load(checkpoint.path_in(d))
  assert ck["time"] == pytest.approx(T_END) and ck["next_output"] == N_ROWS
  assert config.load_scene(os.path.join(d, "config.toml"))["time"]["t_end"] == T_END
  assert not [n for n in os.listdir(d) if n.endswith(".tmp")]


def test_an_interrupted_runs_cost_is_over_the_time_it_reached(tmp_path):
  from sph2p_jax.measure import metrics
  d = tmp_path / "run"
  d.mkdir()
  (d / "config.toml").write_text(config.to_toml(_cfg("time.t_end=1.0")))
  (d / "probes.csv").write_text("t,P\n0.005,0.0\n")
  for summary, cost in (({"status": "interrupted", "wall_s": 7.5, "t_end_s": 1.0,
                          "t_reached_s": 0.06}, 125.0),
                        ({"status": "completed", "wall_s": 7.5, "t_end_s": 0.3}, 25.0)):
    output.write_summary(str(d), summary)            # the second: a summary before
    m = metrics.run_metrics(str(d))                  # t_reached_s, over its t_end
    assert m["status"] == summary["status"] and m["wall_s_per_sim_s"] == pytest.approx(cost)


def test_a_run_extended_past_a_t_end_off_the_output_grid_keeps_its_snapshot_grid(tmp_path):
  """t_end 0.0125 with output every 0.005 and snapshots every 0.01: rows at 0.005, 0.01,
  0.0125; extended to 0.03, the snapshots go on at 0.02 and 0.03 (they were at 0.015 and
  0.025: counted by rows, the row at the old t_end shifted them)."""
  d = str(tmp_path / "run")
  run.run(_cfg("time.t_end=0.0125", "output.snapshot_every=0.01"), d, progress=False)
  assert sorted(_snapshots(d)) == [0.0, 0.01, 0.0125]
  run.resume(d, ["time.t_end=0.03"], progress=False)
  assert [round(t, 9) for t in sorted(_snapshots(d))] == [0.0, 0.01, 0.0125, 0.02, 0.03]
  assert output.read_run(d)["probes"]["t"].tolist() == pytest.approx(
      [0.005, 0.01, 0.0125, 0.015, 0.02, 0.025, 0.03])


def test_resume_of_a_finished_run_says_so(interrupted, capsys):
  d, _, _, _ = interrupted
  assert cli.main(["run", "--resume", d, "--no-progress"]) == 2
  err = capsys.readouterr().err
  assert err.count("\n") == 1 and "nothing to resume" in err and "time.t_end" in err


def test_resume_of_a_finished_float32_run_says_so_and_writes_nothing(tmp_path, capsys):
  """A float32 clock ends just short of t_end (float32 0.06 is 0.0599999987, short by
  more than the 1e-9 s that the check allowed before): the run is finished all the same. Before 2026-12-25 (thirty-seventh session) its resume took no
  step, wrote the last instant's probe row a second time and reported "completed"."""
  d = str(tmp_path / "run")
  run.run(_cfg("numerics.precision=float32", f"time.t_end={T_END}", "output.snapshots=false"),
          d, progress=False)
  assert T_END - 1e-7 < checkpoint.load(checkpoint.path_in(d))["time"] < T_END - 1e-9
  rows = _csv_rows(d)
  assert cli.main(["run", "--resume", d, "--no-progress"]) == 2
  assert "nothing to resume" in capsys.readouterr().err
  assert _csv_rows(d) == rows
  # the instants left to a state at t_end: none (the driver's rule, output_times)
  from sph2p_jax.numerics import driver
  assert len(driver.output_times(float(np.float32(0.7)), 0.7, 0.005)) == 0
  assert driver.output_times(float(np.float32(0.695)), 0.7, 0.005) == pytest.approx([0.7])


def test_periodic_checkpoints_and_extending_a_finished_run(tmp_path, reference):
  d = str(tmp_path / "run")
  summary = run.run(_cfg("time.t_end=0.02", "output.checkpoint_every=0.01",
                         "output.snapshots=false"), d, progress=False)
  assert summary["checkpoints"] == 2                  # t = 0.01 and 0.02 (the end)
  assert summary["checkpoint_bytes"] == os.path.getsize(checkpoint.path_in(d))
  assert checkpoint.load(checkpoint.path_in(d))["next_output"] == 4
  summary = run.resume(d, ["time.t_end=0.03"], progress=False)
  assert summary["status"] == "completed" and summary["checkpoints"] == 3
  assert _csv_rows(d) == _csv_rows(reference[0])[:7]  # the same bits as one run to 0.06
  assert config.load_scene(os.path.join(d, "config.toml"))["time"]["t_end"] == 0.03


def test_a_failed_run_leaves_a_checkpoint_of_its_last_healthy_instant(tmp_path, reference,
                                                                     monkeypatch):
  """A health check fails at 0.015 s: the checkpoint is of 0.01 s, and resuming from it
  (here without the failure) gives the reference trajectory."""
  import jax.numpy as jnp
  from sph2p_jax.numerics import driver, health
  real = driver.Runner.advance_to

  def advance_to(self, state, nbrs, hl, t, physics=None):
    state, nbrs, hl = real(self, state, nbrs, hl, t, physics)
    if t > 0.0149:
      hl = hl.replace(cause=jnp.asarray(health.DENSITY, jnp.int32), bad_step=state.step,
                      bad_time=state.time)
    return state, nbrs, hl

  d = str(tmp_path / "run")
  monkeypatch.setattr(driver.Runner, "advance_to", advance_to)
  with pytest.raises(health.SimulationUnstable):
    run.run(_cfg("time.t_end=0.02", "output.snapshot_every=0.01"), d, progress=False)
  monkeypatch.setattr(driver.Runner, "advance_to", real)
  with open(os.path.join(d, "summary.json")) as f:
    assert json.load(f)["status"] == "unstable"
  ck = checkpoint.load(checkpoint.path_in(d))
  assert ck["next_output"] == 2 and ck["snapshots"] == 2
  assert ck["time"] == pytest.approx(0.01, abs=1e-12) and int(ck["health"]["cause"]) == 0
  summary = run.resume(d, progress=False)
  assert summary["status"] == "completed"
  assert _csv_rows(d) == _csv_rows(reference[0])[:5]
  got, ref = _snapshots(d), _snapshots(reference[0])
  assert sorted(got) == [0.0, 0.01, 0.02]
  for name in output.FIELDS:
    np.testing.assert_array_equal(got[0.02][name], ref[0.02][name], err_msg=name)


def test_sigterm_ends_the_run_like_ctrl_c(tmp_path, monkeypatch, capsys):
  real = output.RunWriter.probe_row

  def probe_row(self, t, values):
    real(self, t, values)
    if t > 0.0099:
      os.kill(os.getpid(), signal.SIGTERM)          # as a batch scheduler's stop would

  monkeypatch.setattr(output.RunWriter, "probe_row", probe_row)
  before = signal.getsignal(signal.SIGTERM)
  d = str(tmp_path / "run")
  args = ["run", SCENE, "--out", d, "--no-progress"]
  for o in BASE + ["time.t_end=1.0", "output.snapshots=false"]:
    args += ["--set", o]
  assert cli.main(args) == 130
  assert signal.getsignal(signal.SIGTERM) == before
  err = capsys.readouterr().err
  assert f"interrupted: outputs up to now are in {d}; continue with" in err
  assert f"run --resume {d}" in err
  with open(os.path.join(d, "summary.json")) as f:
    assert json.load(f)["status"] == "interrupted"
  # the row of 0.01 s was written, the instant not finished: the checkpoint is of 0.005 s
  assert len(_csv_rows(d)) == 1 + 2
  assert checkpoint.load(checkpoint.path_in(d))["next_output"] == 1


def test_a_failure_of_the_metrics_loses_nothing(tmp_path, monkeypatch, capsys):
  """The Zhou metrics run after the last checkpoint: if they raise (a shipped data file
  gone from a broken install, as happened to a run whose package moved under it), the
  run still ends "completed" with its counters in summary.json, the reason named."""
  from sph2p_jax import run as run_mod
  from sph2p_jax.io import data as data_mod

  def broken(*args, **kw):
    raise data_mod.DataError("shipped data file x.csv is missing from the installed "
                             "package: reinstall sph2p_jax")
  monkeypatch.setattr(run_mod.metrics, "zhou_gauges", lambda spec: ("P", {}))
  monkeypatch.setattr(run_mod.metrics, "scene_zhou_metrics", broken)
  d = str(tmp_path / "run")
  summary = run.run(_cfg("time.t_end=0.01"), d, progress=False)
  on_disk = json.loads(open(os.path.join(d, "summary.json")).read())
  assert summary["status"] == on_disk["status"] == "completed"
  assert on_disk["steps"] > 0 and "zhou" not in on_disk
  assert on_disk["metrics_error"].startswith("DataError: shipped data file x.csv")
  assert "the Zhou metrics of" in capsys.readouterr().err
  assert checkpoint.load(os.path.join(d, "checkpoint.h5"))["time"] == pytest.approx(0.01)


def test_force_removes_the_old_checkpoint(tmp_path, monkeypatch):
  """A new run over an old one (--force) must not leave the old run's checkpoint."""
  d = tmp_path / "run"
  d.mkdir()
  (d / "checkpoint.h5").write_bytes(b"old")
  (d / "checkpoint.h5.tmp").write_bytes(b"old")
  (d / "probes.csv").write_text("old")
  monkeypatch.setattr(run, "_execute",
                      lambda spec, out_dir, progress, ck, built: {"ran": True})
  with pytest.raises(run.RunDirExists):
    run.run(_cfg(), str(d))
  assert (d / "checkpoint.h5").exists()
  with pytest.raises(config.ConfigError):            # a bad scene touches nothing,
    run.run({}, str(d), force=True)                 # even with --force,
  assert (d / "checkpoint.h5").exists()
  # nor does one that validates but does not build: a force patch empty on the tank as
  # built at dp 0.07 (0.98 m high: found when the probes are built)
  empty = _cfg("scene.dp=0.07", 'probes.force=[{name="F",start=[3.22,0.99],end=[3.22,1.0]}]')
  with pytest.raises(config.ConfigError, match=r"probes.force\[F\].*is empty on the tank"):
    run.run(empty, str(d), force=True)
  assert sorted(os.listdir(d)) == ["checkpoint.h5", "checkpoint.h5.tmp", "probes.csv"]
  assert run.run(_cfg(), str(d), force=True) == {"ran": True}
  assert sorted(os.listdir(d)) == ["probes.csv"]


def test_an_out_that_cannot_hold_a_run_is_refused_before_the_scene_is_built(tmp_path):
  """--out a file, or a path under one: one line naming it, exit 2, the file kept."""
  afile = tmp_path / "afile"
  afile.write_text("kept")
  for out in (afile, afile / "sub"):
    with pytest.raises(run.RunDirUnusable, match="is a file, not a directory"):
      run.check_dir(str(out), force=True)
    assert cli.main(["run", SCENE, "--out", str(out), "--force", "--no-progress",
                     *[a for kv in BASE for a in ("--set", kv)]]) == 2
  assert afile.read_text() == "kept"
  run.check_dir(str(tmp_path / "new" / "run"), force=False)      # to be made: fine


# ---------------------------------------------------------------------------------------
# CLI: --resume and its errors


@pytest.mark.parametrize("args,message", [
    (["run", "--resume", "{d}", SCENE], "give a SCENE file or --resume DIR, not both"),
    (["run", "--resume", "{d}", "--force"], "--force has no meaning with --resume"),
    (["run", "--resume", "{d}", "--out", "elsewhere"], "--out has no meaning with --resume"),
    (["run"], "a SCENE file is required (or --resume DIR)"),
    (["run", "--resume", "{d}/nope"], "is not a run directory"),
    (["run", "--resume", "{d}"], "holds no checkpoint.h5 to resume from"),
])
def test_resume_usage_errors_exit_2(tmp_path, capsys, args, message):
  args = [a.replace("{d}", str(tmp_path)) for a in args]
  assert cli.main(args + ["--no-progress"]) == 2
  err = capsys.readouterr().err
  assert err.startswith("error: ") and err.count("\n") == 1, err
  assert message in err


def test_resume_refuses_changes_that_would_change_the_run(interrupted, capsys, tmp_path):
  d, _, _, _ = interrupted
  assert cli.main(["run", "--resume", d, "--set", "scene.dp=0.05", "--no-progress"]) == 2
  err = capsys.readouterr().err
  assert "--set scene.dp: a resumed run may change only time.*, health.*" in err
  # nor its time scheme: the kick-drift's state is not a Verlet state
  assert cli.main(["run", "--resume", d, "--set", 'time.scheme="verlet"', "--no-progress"]) == 2
  assert "--set time.scheme: a resumed run may change only" in capsys.readouterr().err
  # a hand-edited config.toml that changes the physics
  import shutil
  copy = str(tmp_path / "copy")
  shutil.copytree(d, copy)
  path = os.path.join(copy, "config.toml")
  with open(path) as f:
    text = f.read()
  with open(path, "w") as f:
    f.write(text.replace("delta = 0.1", "delta = 0.2"))
  assert cli.main(["run", "--resume", copy, "--set", "time.t_end=0.1", "--no-progress"]) == 2
  err = capsys.readouterr().err
  assert err.count("\n") == 1 and "differs from the checkpoint's config in physics.delta" in err


# ---------------------------------------------------------------------------------------
# SIGKILL: a real CLI run, killed, read back, resumed


def _wait_rows(path, n, proc, timeout=300):
  t0 = time.monotonic()
  while time.monotonic() - t0 < timeout:
    if proc.poll() is not None:
      raise AssertionError(f"the run ended before it was killed: {proc.stderr.read()}")
    try:
      with open(path) as f:
        if f.read().count("\n") >= n + 1:
          return
    except FileNotFoundError:
      pass
    time.sleep(0.01)
  raise AssertionError(f"no {n} rows in {path} after {timeout} s")


def _check_readable(d):
  """What a killed run left: whole csv rows, closed snapshot files that open without
  flags, an index naming only those; returns (whole rows, snapshot files)."""
  with open(os.path.join(d, "probes.csv"), newline="") as f:
    lines = f.read().splitlines(keepends=True)
  header = next(csv.reader([lines[0]]))
  whole = [l for l in lines[1:] if l.endswith("\n")]
  assert len(whole) >= len(lines) - 2               # at most the last line is cut short
  rows = [[float(x) for x in next(csv.reader([l]))] for l in whole]
  assert all(len(r) == len(header) for r in rows)
  np.testing.assert_allclose([r[0] for r in rows], EVERY * np.arange(1, len(rows) + 1),
                             rtol=0, atol=1e-9)
  grids = ET.parse(os.path.join(d, "results.xdmf")).getroot().findall("Domain/Grid/Grid")
  files = output.snapshot_files(d)
  assert [k for k, _ in files] == list(range(len(files)))
  n = None
  for k, path in files:
    with h5py.File(path, "r") as f:                  # plain open: no SWMR, no flags
      n = n or f["position"].shape[0]
      assert f["position"].shape == f["velocity"].shape == (n, 2), path
      for name in ("density", "pressure", "phase", "kind"):
        assert f[name].shape == (n,), path
      assert np.all(np.isfinite(f["position"][()])) and np.all(f["density"][()] > 0), path
      assert f.attrs["time"] == pytest.approx(EVERY * k, abs=1e-9), path
  # the index names the files written but (a kill between the two) the last one
  assert len(files) - 1 <= len(grids) <= len(files)
  assert len(rows) <= len(files) <= len(rows) + 1   # t = 0, one per row (row first, then
  return len(rows), len(files)                      # its snapshot)


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
  d = str(tmp_path_factory.mktemp("killed") / "run")
  args = ["-m", "sph2p_jax", "run", SCENE, "--out", d, "--no-progress"]
  for o in BASE + ["time.t_end=1.0", "output.snapshot_every=0.005",
                   "output.checkpoint_every=0.02"]:
    args += ["--set", o]
  proc = subprocess.Popen([sys.executable, *args], cwd=ROOT, env=_env(),
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
  with _killed_at_exit(proc):
    _wait_rows(os.path.join(d, "probes.csv"), 8, proc)
  assert proc.returncode == -signal.SIGKILL
  rows, snaps = _check_readable(d)
  ck = checkpoint.load(checkpoint.path_in(d))
  resumed = _cli("run", "--resume", d, "--set", f"time.t_end={T_END}", "--no-progress")
  return d, rows, snaps, ck, resumed


def test_a_killed_run_keeps_whole_rows_and_snapshots(killed):
  _, rows, snaps, ck, _ = killed
  assert rows >= 8 and snaps >= 8
  # the periodic checkpoint is of an instant before the kill, a multiple of 0.02 s
  k = ck["time"] / 0.02
  assert round(k) >= 1 and abs(k - round(k)) < 1e-6, ck["time"]
  assert ck["next_output"] <= rows and ck["snapshots"] <= snaps


def test_a_killed_run_resumes_to_the_reference_trajectory(killed, reference):
  d, _, _, ck, proc = killed
  assert proc.returncode == 0, proc.stderr[-3000:]
  assert "Traceback" not in proc.stderr
  assert proc.stdout.startswith("done: ") and "resumed at t = " in proc.stdout
  rows = _csv_rows(d)
  ref_rows = _csv_rows(reference[0])
  assert rows == ref_rows                              # no row lost, none twice, same bits
  got, ref = _snapshots(d), _snapshots(reference[0])
  assert sorted(got) == [round(EVERY * k, 9) for k in range(N_ROWS + 1)]
  assert [k for k, _ in output.snapshot_files(d)] == list(range(N_ROWS + 1))
  for t, s in ref.items():                             # 0, 0.01, ... 0.06: both sides of the kill
    for name in output.FIELDS:
      np.testing.assert_array_equal(got[t][name], s[name], err_msg=f"{name} at t = {t}")
  grids = ET.parse(os.path.join(d, "results.xdmf")).getroot().findall("Domain/Grid/Grid")
  assert len(grids) == N_ROWS + 1
  with open(os.path.join(d, "summary.json")) as f:
    summary = json.load(f)
  assert summary["status"] == "completed"
  assert summary["resumed_from_t"] == [pytest.approx(ck["time"])]
  assert summary["steps"] == reference[1]["steps"]


# ---------------------------------------------------------------------------------------
# the writer under SIGKILL at random moments (no simulation: large records, fast)

STRESS = textwrap.dedent("""
    import sys, types, numpy as np
    from sph2p_jax.io import checkpoint, output
    d = sys.argv[1]
    n = 40000
    w = output.RunWriter(d, ["P", "H"], "[time]\\n", 2)
    def arr(k):
      z = np.full((n, 2), float(k)); s = np.full(n, float(k)); i = np.full(n, k % 2, np.int8)
      return dict(position=z, velocity=z, density=s, pressure=s, phase=i, kind=i)
    w.snapshot(0.0, 0, arr(0))
    k = 0
    while True:
      k += 1
      w.probe_row(0.005 * k, {"P": float(k), "H": -float(k)})
      w.snapshot(0.005 * k, k, arr(k))
      a = arr(k)
      st = types.SimpleNamespace(position=a["position"], velocity=a["velocity"],
          density=a["density"], velocity_prev=a["velocity"], density_prev=a["density"],
          mass=a["density"], phase=a["phase"], kind=a["kind"], time=np.float64(0.005 * k),
          step=np.int32(k), dt_prev=np.float64(1e-4))
      nb = types.SimpleNamespace(idx=np.full((n, 30), k, np.int32), reference_position=a["position"],
          error=types.SimpleNamespace(code=np.uint8(0)), max_occupancy=30, cell_list_capacity=9)
      hl = types.SimpleNamespace(t_target=np.float64(0.005 * k), dt_first=np.float64(1e-4),
          dt_min=np.float64(1e-4), cause=np.int32(0), bad_step=np.int32(-1), bad_time=np.float64(0),
          rebuilds=np.int32(0), confined=np.int32(0))
      checkpoint.save(checkpoint.path_in(d), state=st, nbrs=nb, health=hl, next_output=k,
                      snapshots=k + 1, config_toml="[time]\\n")
      print(k, flush=True)
""")


def test_writer_and_checkpoint_survive_sigkill_at_random_moments(tmp_path):
  rng = np.random.default_rng(8)
  script = tmp_path / "stress.py"
  script.write_text(STRESS)
  for trial in range(4):
    d = str(tmp_path / f"t{trial}")
    proc = subprocess.Popen([sys.executable, str(script), d], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    with _killed_at_exit(proc):
      assert proc.stdout.readline().strip() == "1", proc.stderr.read()
      time.sleep(float(rng.uniform(0.05, 0.8)))
    with open(os.path.join(d, "probes.csv"), newline="") as f:
      lines = f.read().splitlines(keepends=True)
    rows = [next(csv.reader([l])) for l in lines[1:] if l.endswith("\n")]
    assert rows and all(len(r) == 3 for r in rows)
    assert [float(r[1]) for r in rows] == list(range(1, len(rows) + 1))
    files = output.snapshot_files(d)
    assert [k for k, _ in files] == list(range(len(files)))
    for k, path in files:                            # every file whole, opened plainly
      with h5py.File(path, "r") as f:
        for name in output.FIELDS:
          np.testing.assert_array_equal(f[name][()].ravel()[[0, -1]],
                                        [k % 2 if name in ("phase", "kind")
                                         else float(k)] * 2, err_msg=f"{k}/{name}")
    assert len(rows) <= len(files) <= len(rows) + 1
    grids = ET.parse(os.path.join(d, "results.xdmf")).getroot().findall("Domain/Grid/Grid")
    assert len(files) - 1 <= len(grids) <= len(files)   # it names no file not yet there
    ck = checkpoint.load(checkpoint.path_in(d))      # the old one or the new one, whole
    assert ck["next_output"] in (len(rows), len(rows) - 1)
    assert ck["state"]["position"][0, 0] == ck["next_output"]
    # and the run can be continued from it
    output.RunWriter(d, ["P", "H"], "[time]\n", 2,
                     resume=(ck["next_output"], ck["snapshots"])).close()
    back = output.read_run(d)
    assert back["probes"]["P"].size == ck["next_output"]
    assert len(back["snapshots"]) == ck["snapshots"]


def test_a_resume_refuses_a_probes_csv_edited_by_hand_and_clears_what_was_read(tmp_path):
  """probes.csv's rows up to the checkpoint must increase in t and end at its instant: a
  row inserted or removed by hand was taken (the run went on with rows missing or twice,
  its metrics computed on them). A resume that goes on removes what was read from the
  earlier part (summary.json of the earlier t_end, measure.csv, plot's figures) and the
  .tmp files a kill left (summary.json.tmp, checkpoint.h5.tmp)."""
  d = str(tmp_path / "run")
  run.run(_cfg("time.t_end=0.02", "output.snapshot_every=0.01"), d, progress=False)
  path = os.path.join(d, "probes.csv")
  good = open(path).read()
  header, *rows = good.splitlines(keepends=True)
  assert len(rows) == 4
  for edited, message in (
      ([rows[0], rows[0]] + rows[1:], "its t column does not increase at row 2"),
      ([rows[0]] + rows[2:] + [rows[3].replace("0.02,", "0.025,", 1)],
       "its row 4 is at t = 0.025 s, the checkpoint's instant 0.02 s")):
    open(path, "w").write(header + "".join(edited))
    with pytest.raises(run.ResumeError, match=message):
      run.resume(d, ["time.t_end=0.03"], progress=False)
    assert open(path).read() == header + "".join(edited)          # nothing changed
  open(path, "w").write(good)
  for name in ("measure.csv", "summary.json.tmp", "checkpoint.h5.tmp"):
    open(os.path.join(d, name), "w").write("old")
  os.makedirs(os.path.join(d, "figures"), exist_ok=True)
  open(os.path.join(d, "figures", "pressure.png"), "w").write("old")
  real = output.RunWriter.probe_row
  seen = {}

  def probe_row(self, t, values):                 # while the resumed part runs
    seen.setdefault("summary", os.path.exists(os.path.join(d, "summary.json")))
    return real(self, t, values)

  with pytest.MonkeyPatch.context() as mp:
    mp.setattr(output.RunWriter, "probe_row", probe_row)
    summary = run.resume(d, ["time.t_end=0.03"], progress=False)
  assert seen == {"summary": False}               # not the earlier part's "completed"
  assert summary["status"] == "completed" and summary["t_end_s"] == 0.03
  left = set(os.listdir(d))
  assert not left & {"measure.csv", "summary.json.tmp", "checkpoint.h5.tmp"}, left
  assert os.listdir(os.path.join(d, "figures")) == []


def test_a_stop_while_the_last_files_are_written_waits_for_them(capsys):
  """SIGTERM (made a KeyboardInterrupt by the command line) during the run's final
  checkpoint and summary: a stop there left checkpoint.h5.tmp and no checkpoint, or no
  summary, and the finished run could not be resumed nor summarised."""
  import threading
  assert threading.current_thread() is threading.main_thread()   # where signals land
  done = []
  with cli._sigterm_interrupts():
    with run._signals_deferred():
      os.kill(os.getpid(), signal.SIGTERM)
      time.sleep(0.05)
      done.append("finished")
  assert done == ["finished"]
  assert "signal 15 arrived while the run's last files were written" in capsys.readouterr().err
  with pytest.raises(KeyboardInterrupt):          # outside, the stop is a stop again
    with cli._sigterm_interrupts():
      os.kill(os.getpid(), signal.SIGTERM)
      time.sleep(0.05)
