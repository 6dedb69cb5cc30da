"""End to end: `python -m sph2p_jax run` on a coarse, short Zhou scene, then `plot`.

The run is done once per module (a subprocess, ~20 s) and shared by the tests below.
"""
from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from sph2p_jax import cli
from sph2p_jax.measure import metrics
from sph2p_jax.io import config, output

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join("configs", "zhou1999_two_phase.toml")
# the files, not the physics: u_max 0 (c = 10 sqrt(gL), the earlier default) halved the
# steps under the paper's air; with real air (331.6 m/s) the air sets the step either way
OVERRIDES = ["scene.dp=0.06", "time.t_end=0.05", "physics.u_max=0"]
EVERY = 0.005
N_ROWS = 10                           # 0.05 s / output.every
FILES = ("probes.csv", "results.xdmf", "config.toml", "provenance.json", "summary.json",
         "snapshots/part_000000.h5", "snapshots/part_000001.h5")


def _cli(*args, timeout=600):
  env = dict(os.environ)
  env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
  env.setdefault("MPLBACKEND", "Agg")
  return subprocess.run([sys.executable, "-m", "sph2p_jax", *args], cwd=ROOT, env=env,
                        capture_output=True, text=True, timeout=timeout)


FRAGMENT = os.path.join("configs", "fragments", "impact_force.toml")   # the force F


def _run_args(out):
  args = ["run", SCENE, "--out", out, "--with", FRAGMENT]
  for o in OVERRIDES:
    args += ["--set", o]
  return args + ["--no-progress"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
  out = str(tmp_path_factory.mktemp("cli") / "zhou")
  proc = _cli(*_run_args(out))
  return out, proc


@pytest.fixture(scope="module")
def summary(run_dir):
  with open(os.path.join(run_dir[0], "summary.json")) as f:
    return json.load(f)


@pytest.fixture(scope="module")
def probe_rows(run_dir):
  with open(os.path.join(run_dir[0], "probes.csv")) as f:
    return list(csv.reader(f))


def test_run_exits_0(run_dir):
  out, proc = run_dir
  assert proc.returncode == 0, proc.stderr[-3000:]
  assert "Traceback" not in proc.stderr
  assert proc.stdout.startswith("done: ")
  assert f"outputs in {out}" in proc.stdout


def test_every_output_file_exists(run_dir):
  out, _ = run_dir
  for name in FILES:
    path = os.path.join(out, name)
    assert os.path.isfile(path) and os.path.getsize(path) > 0, name
  assert not [n for n in os.listdir(out) if n.endswith(".tmp")]


def test_probes_csv(probe_rows):
  head = probe_rows[0]
  assert head == ["t", "P", "P_D90", "P2", "P006", "P030", "P060", "H1", "S1", "runup", "front", "F"]
  body = np.array([[float(x) for x in r] for r in probe_rows[1:]])
  assert body.shape == (N_ROWS, len(head))
  col = lambda *names: body[:, [head.index(n) for n in names]]
  np.testing.assert_allclose(body[:, 0], EVERY * np.arange(1, N_ROWS + 1), rtol=0, atol=1e-9)
  assert np.all(np.isfinite(body))
  # in 0.05 s the front has barely left x = 1.2 m: the gauges at 2.2 m and 2.7 m are dry,
  # and the impact wall feels only the air (|p| << rho g H = 5.9 kPa)
  front = col("front")[:, 0]
  assert np.all(np.abs(front - 1.2) < 0.06), front
  assert np.all(np.diff(front) >= -1e-6), "the front must not recede while it collapses"
  np.testing.assert_array_equal(col("H1", "S1"), 0.0)
  wall = col("P", "P_D90", "P2", "P006", "P030", "P060")
  assert np.all(np.abs(wall) < 500.0), wall
  # the force on the impact wall: the air's alone, against rho g H^2 / 2 = 1.8 kN/m of water
  assert np.all(np.abs(col("F")) < 100.0), col("F")


def test_summary(summary):
  assert summary["status"] == "completed"
  n = summary["particles"]
  assert n["total"] == n["boundary"] + n["water"] + n["air"]
  assert n["water"] == 20 * 10                     # 1.2 m x 0.6 m at dp = 0.06
  assert n["water"] + n["air"] == 54 * 17          # round(3.22/0.06) x round(1.0/0.06)
  cfg = config.load_scene(os.path.join(ROOT, SCENE), OVERRIDES, [os.path.join(ROOT, FRAGMENT)])
  assert n["total"] == config.estimate_particles(cfg)
  assert summary["steps"] > 0 and summary["chunks"] > 0
  assert 0 < summary["neighbour_rebuilds"] < summary["steps"]
  assert summary["steps_per_rebuild"] == pytest.approx(
      summary["steps"] / summary["neighbour_rebuilds"], rel=1e-12)
  assert summary["compile_s"] > 0 and summary["run_s"] > 0 and summary["reallocation_s"] >= 0
  assert summary["t_end_s"] == 0.05
  assert summary["particle_steps_per_s"] == pytest.approx(
      n["total"] * summary["steps"] / summary["run_s"], rel=1e-9)
  # the acoustic CFL step is ~ 0.2 h / c: a few hundred steps at least in 0.05 s
  assert summary["steps"] >= 100
  # the comparison with the simulated reference at every height it has, as `metrics`
  # prints it; None here: 0.05 s does not cover the window t* in [2.2, 7]
  assert summary["zhou"]["vs_sph_H400"] == {
      "trixi-H400-P160": None, "trixi-H400-P006": None, "trixi-H400-P030": None,
      "trixi-H400-P060": None, "decourcy-H400-P160": None}


def test_config_toml_is_the_resolved_scene(run_dir):
  out, _ = run_dir
  expected = config.load_scene(os.path.join(ROOT, SCENE), OVERRIDES, [os.path.join(ROOT, FRAGMENT)])
  assert config.load_scene(os.path.join(out, "config.toml")) == expected
  assert expected["scene"]["dp"] == 0.06 and expected["time"]["t_end"] == 0.05


def test_read_run_matches_csv_and_summary(run_dir, probe_rows, summary):
  out, _ = run_dir
  run = output.read_run(out)
  body = np.array([[float(x) for x in r] for r in probe_rows[1:]])
  for k, name in enumerate(probe_rows[0]):
    np.testing.assert_array_equal(run["probes"][name], body[:, k])
  snaps = run["snapshots"]
  assert [s["time"] for s in snaps] == [0.0, 0.05]   # t = 0 and t_end (snapshot_every)
  assert snaps[0]["step"] == 0 and snaps[-1]["step"] == summary["steps"]
  n = summary["particles"]
  for s in snaps:
    assert s["position"].shape == (n["total"], 2)
    assert int((s["kind"] == 1).sum()) == n["boundary"]
    assert int(((s["kind"] == 0) & (s["phase"] == 0)).sum()) == n["water"]
    assert int(((s["kind"] == 0) & (s["phase"] == 1)).sum()) == n["air"]
  # walls do not move, fluid does
  wall = snaps[0]["kind"] == 1
  np.testing.assert_array_equal(snaps[0]["position"][wall], snaps[-1]["position"][wall])
  assert np.abs(snaps[-1]["velocity"][~wall]).max() > 0.01
  with open(os.path.join(out, "config.toml")) as f:
    assert run["config"] == f.read()
  assert run["summary"] == summary


def test_snapshots_hold_the_wall_pressure_of_the_wall_model(run_dir):
  """The scene's adami walls are written with their wall pressure (rhs.wall_values), as
  DualSPHysics writes its boundary particles' pressure: at t = 0 the floor's first layer
  under the column reads rho g (0.6 m + dp / 2) within 2 %; beyond the column's reach,
  under the air, about nothing (the EOS of a wall at rho0 would read 0 everywhere)."""
  s0 = output.read_run(run_dir[0])["snapshots"][0]
  x, wall, dp = s0["position"], s0["kind"] == 1, 0.06
  first = wall & (np.abs(x[:, 1] + dp / 2) < 1e-6)
  under = first & (x[:, 0] > 0.1) & (x[:, 0] < 1.1)
  dry = first & (x[:, 0] > 1.5) & (x[:, 0] < 3.0)
  assert under.sum() >= 10 and dry.sum() >= 10
  np.testing.assert_allclose(s0["pressure"][under], 1000.0 * 9.81 * (0.6 + dp / 2),
                             rtol=0.02)
  assert np.abs(s0["pressure"][dry]).max() < 20.0


def test_xdmf_names_existing_datasets(run_dir, summary):
  out, _ = run_dir
  root = ET.parse(os.path.join(out, "results.xdmf")).getroot()
  grids = root.findall("Domain/Grid/Grid")
  assert len(grids) == 2
  n = summary["particles"]["total"]
  checked = 0
  for k, g in enumerate(grids):
    assert int(g.find("Topology").get("NumberOfElements")) == n
    for item in g.iter("DataItem"):
      assert item.get("Format") == "HDF"
      file, path = item.text.strip().split(":", 1)
      assert file == f"snapshots/part_{k:06d}.h5"
      with h5py.File(os.path.join(out, file), "r") as f:   # closed files: no flags
        assert path in f, path
        dims = tuple(int(x) for x in item.get("Dimensions").split())
        assert f[path].shape == dims, path
        assert f[path].dtype.itemsize == int(item.get("Precision")), path
      checked += 1
  assert checked == 2 * 11                # topology, geometry, 5 attributes, 4 aliases


def test_rerun_without_force_exits_2_and_keeps_files(run_dir):
  out, _ = run_dir
  before = {}
  for name in FILES:
    path = os.path.join(out, name)
    with open(path, "rb") as f:
      before[name] = (f.read(), os.stat(path).st_mtime_ns)
  proc = _cli(*_run_args(out))
  assert proc.returncode == 2
  lines = proc.stderr.strip().splitlines()
  assert len(lines) == 1, proc.stderr
  assert lines[0].startswith("error: ") and "--force" in lines[0] and out in lines[0]
  assert "Traceback" not in proc.stderr
  for name, (data, mtime) in before.items():
    path = os.path.join(out, name)
    with open(path, "rb") as f:
      assert f.read() == data, name
    assert os.stat(path).st_mtime_ns == mtime, name


def test_bad_scene_exits_2_with_one_line(tmp_path):
  with open(os.path.join(ROOT, SCENE)) as f:
    text = f.read().replace("dp = 0.03", "dpp = 0.03")
  scene = tmp_path / "bad.toml"
  scene.write_text(text)
  out = tmp_path / "never"
  proc = _cli("run", str(scene), "--out", str(out), "--no-progress", timeout=120)
  assert proc.returncode == 2
  assert proc.stderr == "error: scene.dpp: unknown key (did you mean 'dp'?)\n"
  assert proc.stdout == ""
  assert not out.exists()


@pytest.mark.parametrize("args,message", [
    (["--set", "scene.dp"], "error: scene.dp: an override must read KEY=VALUE"),
    (["--set", "scene.dp=-1"], "error: scene.dp: must be greater than 0, got -1"),
    (["--set", "output.snapshot_every=0.007"],
     "error: output.snapshot_every: must be a whole multiple of output.every = 0.005 s"),
])
def test_bad_overrides_exit_2_in_process(capsys, tmp_path, args, message):
  rc = cli.main(["run", os.path.join(ROOT, SCENE), "--out", str(tmp_path / "o"), *args])
  err = capsys.readouterr().err
  assert rc == 2
  assert err.endswith("\n") and err.count("\n") == 1
  assert err.startswith(message), err
  assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("command", ["run", "calibrate"])
def test_a_scene_beyond_the_machines_memory_exits_2_before_building(capsys, tmp_path,
                                                                     monkeypatch, command):
  monkeypatch.setattr(config, "_available_memory", lambda: 2**20)     # 1 MiB left
  args = (["--out", str(tmp_path / "o")] if command == "run" else
          ["--data", "buchner-P1", "--params", "gas_alpha", "--out", str(tmp_path / "o")])
  rc = cli.main([command, os.path.join(ROOT, SCENE), *args])
  err = capsys.readouterr().err
  assert rc == 2 and err.count("\n") == 1, err
  assert "more than this machine can hold (0.0 GiB available): raise dp" in err, err
  assert not (tmp_path / "o").exists()


def test_missing_scene_exits_2_in_process(capsys, tmp_path):
  rc = cli.main(["run", str(tmp_path / "nope.toml")])
  assert rc == 2
  assert capsys.readouterr().err == f"error: scene file not found: {tmp_path / 'nope.toml'}\n"


def test_plot_writes_the_figures(run_dir, capsys):
  out, _ = run_dir
  assert cli.main(["plot", out]) == 0
  stdout = capsys.readouterr().out
  for name in ("profiles.png", "pressure.png", "levels.png", "wall_pressure.png", "forces.png",
               "pocket.png"):
    path = os.path.join(out, "figures", name)
    assert os.path.isfile(path), name
    with open(path, "rb") as f:
      assert f.read(8) == b"\x89PNG\r\n\x1a\n", name
    assert os.path.getsize(path) > 10_000, name
    assert path in stdout


def test_plot_of_a_run_without_snapshots_draws_the_probes_figures_and_says_so(
    run_dir, tmp_path, capsys):
  """output.snapshots = false leaves probes.csv only: the figures read from it are drawn,
  those read from the snapshots are not, and stderr says which and why."""
  bare = str(tmp_path / "bare")
  shutil.copytree(run_dir[0], bare, ignore=shutil.ignore_patterns("figures"))
  for _, path in output.snapshot_files(bare):
    os.remove(path)
  os.remove(os.path.join(bare, "results.xdmf"))
  assert cli.main(["plot", bare, "--compare", run_dir[0]]) == 0
  captured = capsys.readouterr()
  drawn = sorted(os.listdir(os.path.join(bare, "figures")))
  assert drawn == ["forces.png", "levels.png", "lobovsky.png", "pressure.png",
                   "wall_pressure.png"], drawn
  assert captured.err == (f"not drawn: profiles.png and pocket.png ({bare} holds no "
                          "snapshots: output.snapshots was off, or the run stopped "
                          "before its first)\n")


def test_plot_of_a_damaged_run_exits_2_with_one_line(tmp_path, capsys):
  """A config.toml that is not TOML: plots.PlotError, printed as one error line."""
  d = tmp_path / "damaged"
  d.mkdir()
  (d / "config.toml").write_text("[scene\n")
  (d / "probes.csv").write_text("t\n")
  assert cli.main(["plot", str(d)]) == 2
  err = capsys.readouterr().err
  assert err.startswith("error: ") and err.count("\n") == 1 and "config.toml" in err, err


def test_plot_of_a_directory_without_a_run_exits_2(tmp_path, capsys):
  assert cli.main(["plot", str(tmp_path)]) == 2
  err = capsys.readouterr().err
  assert err == f"error: {tmp_path} holds no probes.csv: is it a run directory?\n"


def test_paraview_reads_the_finished_run(run_dir, summary):
  """ParaView's Xdmf3 reader sees what read_run sees: the same time steps, every particle
  a drawable vertex, the five arrays, the same densities and pressures."""
  from helpers import paraview_check
  out, _ = run_dir
  [seen] = paraview_check(out)
  snaps = output.read_run(out)["snapshots"]
  assert [s["time"] for s in seen["steps"]] == [s["time"] for s in snaps] == [0.0, 0.05]
  for step, snap in zip(seen["steps"], snaps):
    assert step["points"] == step["cells"] == summary["particles"]["total"]
    assert step["arrays"] == ["Idp", "Press", "Rhop", "Vel", "density", "kind", "phase",
                              "pressure", "velocity"]
    assert step["density"] == [snap["density"].min(), snap["density"].max()]
    # DualSPHysics' names read the same data; Idp is the particle's index
    assert step["aliases"] == {"Rhop": step["density"], "Press": step["pressure"],
                               "Idp": [0.0, float(summary["particles"]["total"] - 1)]}
    # the walls' pressure too (their wall model's: the deepest floor layer's at t = 0)
    assert step["pressure"] == [snap["pressure"].min(), snap["pressure"].max()]


def test_metrics_row_of_a_run_that_reads_the_experiment(tmp_path, capsys):
  """`metrics DIR` on a run directory whose probes are the measurements themselves: the
  RMSEs are ~0 and the features are the experiment's (shared definitions, metrics.py)."""
  from sph2p_jax.io import data
  cfg = config.load_scene(os.path.join(ROOT, "configs", "zhou1999_two_phase.toml"))
  (tmp_path / "config.toml").write_text(config.to_toml(cfg))
  # every 5 ms and at the simulated reference's own instants (its series is spiky: read
  # every 5 ms only, the 6 mm sensor would miss itself by 0.11)
  t = np.unique(np.concatenate([np.arange(0.0, 1.8, 0.005), data.load("trixi-H400-P006").t]))
  cols = {"P": data.load("buchner-P1"), "P2": data.load("buchner-P2"),
          "P006": data.load("trixi-H400-P006"), "P030": data.load("trixi-H400-P030"),
          "P060": data.load("trixi-H400-P060"),
          "H1": data.load("zhou-H1"), "S1": data.load("zhou-H2"),
          "P_D90": data.load("trixi-H400-P160")}      # the face probe: another series
  vals = {k: np.interp(t, s.t, s.value) for k, s in cols.items()}
  lines = [",".join(["t", *cols, "front"])] + [",".join(repr(float(v)) for v in (
      a, *(vals[k][i] for k in cols), 0.0)) for i, a in enumerate(t)]
  (tmp_path / "probes.csv").write_text("\n".join(lines) + "\n")
  assert cli.main(["metrics", str(tmp_path)]) == 0
  out = capsys.readouterr().out.splitlines()
  assert out[0].startswith("| run | impact t* |") and len(out) == 3
  cells = [c.strip() for c in out[2].strip("|").split("|")]
  assert float(cells[1]) == pytest.approx(2.49, abs=0.03)        # impact t*
  assert float(cells[3]) == pytest.approx(0.54, abs=0.02)        # plateau p*
  assert float(cells[5]) < 0.02 and float(cells[6]) < 0.02       # RMSE p*
  assert float(cells[7]) < 0.02                                  # RMSE p* at P2
  assert float(cells[8]) < 0.02 and float(cells[9]) < 0.02       # level RMSE [m]
  # against the simulated reference: the lower sensors read it (~0); P reads Buchner's P1,
  # which the reference misses by its RMSE at its own samples in [2.2, 7]
  ref, exp = data.load("trixi-H400-P160"), data.load("buchner-P1")
  rt = data.nondimensional_time(ref.t)
  w = (rt >= 2.2) & (rt <= 7.0)
  gap = np.sqrt(np.mean((np.interp(ref.t[w], exp.t, exp.value) - ref.value[w]) ** 2))
  # the wave thrown back lifts each gauge over H / 3 when the experiment's does
  run_rise, exp_rise = (part.strip(" )").split(" / ") for part in cells[10].split(" ("))
  assert [float(v) for v in run_rise] == pytest.approx([float(v) for v in exp_rise], abs=0.01)
  assert [float(v) for v in exp_rise] == pytest.approx([1.357, 1.618], abs=0.002)
  vs_p, low = cells[11].split(" (")
  assert float(vs_p) == pytest.approx(gap / data.RHO_WATER / data.G / data.H_COLUMN, abs=0.01)
  assert 0.25 < float(vs_p) < 0.4
  assert all(float(v) < 0.02 for v in low.rstrip(")").split(" / "))
  # no snapshots (entrapped air, the air's Mach number, the highest water), no summary
  assert len(cells) == len(metrics.TABLE_COLUMNS) and cells[12:] == ["-"] * 6
  assert cli.main(["metrics", str(tmp_path / "missing")]) == 2
  capsys.readouterr()
  # by window of t*: the experiment read against itself, ~0 in each; the header counts
  # Buchner's samples per window (they add up to the whole's)
  assert cli.main(["metrics", str(tmp_path), "--windows", "2.2,3,5.5,7"]) == 0
  head, rule, row = capsys.readouterr().out.splitlines()
  cols = [c.strip() for c in head.strip("|").split("|")]
  assert cols[0] == "run" and cols[1].startswith("[2.2, 3] (") and cols[4].startswith("[2.2, 7] (")
  counts = [int(c.rsplit("(", 1)[1].rstrip(")")) for c in cols[1:]]
  assert sum(counts[:3]) >= counts[3] > 0
  assert all(float(v) < 0.02 for v in row.strip("|").split("|")[1:])
  for bad in ("3,2.2", "nan,3", "2.2,inf", "2.2,x"):
    assert cli.main(["metrics", str(tmp_path), "--windows", bad]) == 2
    assert capsys.readouterr().err.startswith("error: --windows: ")
  # a window from t* 0: probes.csv starts one output interval in, within the tolerance
  assert cli.main(["metrics", str(tmp_path), "--windows", "0,2.2,7"]) == 0
  assert "-" not in capsys.readouterr().out.splitlines()[2].split("|")[2]
  # --probe: another pressure probe read as P's, the simulated reference at P's height
  # with it (here the reference itself: ~0 against it, its own miss of the experiment)
  assert cli.main(["metrics", str(tmp_path), "--probe", "P_D90"]) == 0
  cells = [c.strip() for c in capsys.readouterr().out.splitlines()[2].strip("|").split("|")]
  assert cells[0] == f"{tmp_path.name} (P_D90)"
  assert float(cells[5]) == pytest.approx(0.329, abs=0.01)   # docs/validation.md's row
  assert float(cells[11].split(" (")[0]) < 0.02
  assert cli.main(["metrics", str(tmp_path), "--probe", "P_D90", "--windows", "2.2,7"]) == 0
  row = capsys.readouterr().out.splitlines()[2]
  assert row.startswith(f"| {tmp_path.name} (P_D90) |") and float(row.split("|")[2]) > 0.25
  for args in (["--probe", "H1"], ["--probe", "nope"], ["--probe", "nope", "--windows", "2.2,7"]):
    assert cli.main(["metrics", str(tmp_path), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no pressure probe" in err and "P_D90" in err, err
    assert ("--windows" in err) == (args == ["--probe", "H1"]), err
  # a level gauge at Zhou's H1 by window: against Zhou's H1 in m (~0, the gauge read
  # against itself), the header counting Zhou's H1 samples
  assert cli.main(["metrics", str(tmp_path), "--probe", "H1", "--windows", "0,5,7"]) == 0
  head, _, row = capsys.readouterr().out.splitlines()
  t_star = data.nondimensional_time(data.load("zhou-H1").t)
  assert head.split("|")[2].strip() == f"[0, 5] ({int(np.sum((t_star >= 0) & (t_star <= 5)))})"
  assert row.startswith(f"| {tmp_path.name} (H1) |")
  # (the 5 ms samples miss a little of the steep rise at 1.36 s: 0.1 m in 15 ms)
  assert all(float(v) < 0.02 for v in row.strip("|").split("|")[1:])


def test_calibrate_is_a_command_of_both_entry_points(capsys):
  """`python -m sph2p_jax calibrate ...` and `python -m sph2p_jax.calibrate ...` run the
  same command line (cli.calibrate_main); bad input ends in one line and exit code 2."""
  assert cli.main(["calibrate", SCENE, "--data", "buchner-P1", "--params", "nope"]) == 2
  err = capsys.readouterr().err
  assert err.count("\n") == 1 and "--params" in err and "gas_alpha" in err
  proc = subprocess.run([sys.executable, "-m", "sph2p_jax.calibrate", "--help"], cwd=ROOT,
                        capture_output=True, text=True, timeout=120)
  assert proc.returncode == 0 and "--landscape" in proc.stdout, proc.stderr[-2000:]
  assert "usage: python -m sph2p_jax.calibrate" in proc.stdout


def test_metrics_of_the_run_read_its_snapshots(run_dir):
  """The snapshot columns of `metrics` on a real two-phase run: the air barely moves in
  the first 0.05 s (Mach number and density change small but read), the highest water
  is the column's top particle (0.6 m less half a spacing), no pocket yet."""
  m = metrics.run_metrics(run_dir[0])
  assert 0.0 < m["air_mach_max"] < 0.05 and 0.0 < m["air_density_change_max"] < 0.01
  assert m["highest_water_m"] == pytest.approx(0.6 - 0.03, abs=0.01)
  assert m["entrapped_air_max_m2"] == 0.0 and m["tank_height_m"] == 1.0
  # the pocket as the water encloses it, at every snapshot: none yet
  from sph2p_jax.io import output
  assert len(m["enclosed_void"]) == len(output.snapshot_files(run_dir[0])) > 1
  assert m["enclosed_void_max_m2"] == 0.0 and m["enclosed_void"][0] == [0.0, 0.0]
  # nothing has reached a wall's first layer yet (the lattice sits dp / 2 inside)
  assert 0.0 <= m["into_walls_max_dp"] < 0.5 and m["into_walls_past_first_layer_max"] == 0


def test_measure_reads_probes_on_the_snapshots_after_the_run(run_dir, tmp_path, capsys):
  """`measure DIR` (measure/post.py, DualSPHysics' MeasureTool): the run's own probes read
  on its snapshots equal probes.csv at those instants (the same functions on the same
  state, to float32 round-off); a fragment's probes replace the run's of their kind; a
  fragment that changes anything but the probes, an existing output and a run without
  snapshots are refused with one line."""
  out, _ = run_dir
  run = output.read_probes(out)
  target = str(tmp_path / "m.csv")
  assert cli.main(["measure", out, "--out", target]) == 0
  assert "at 2 snapshots" in capsys.readouterr().out
  got = output.read_table(target)
  assert list(got) == list(run) and got["t"].tolist() == [0.0, 0.05]
  i = int(np.argmin(np.abs(run["t"] - 0.05)))
  assert run["t"][i] == pytest.approx(0.05)
  for name in run:
    if name != "t":
      assert got[name][1] == pytest.approx(run[name][i], rel=1e-5, abs=1e-3), name
  frag = tmp_path / "extra.toml"
  frag.write_text('[[probes.pressure]]\nname = "Y120"\npoint = [3.22, 0.12]\n\n'
                  '[[probes.pressure]]\nname = "Q"\npoint = [3.22, 0.16]\n')
  assert cli.main(["measure", out, "--with", str(frag), "--out", target, "--force"]) == 0
  capsys.readouterr()
  got = output.read_table(target)
  assert list(got) == ["t", "Y120", "Q", "H1", "S1", "runup", "front", "F"]   # pressure ones replaced
  assert got["Q"][1] == pytest.approx(run["P"][i], rel=1e-5, abs=1e-3)   # P's point
  assert np.all(np.isfinite(got["Y120"]))
  assert cli.main(["measure", out, "--out", target]) == 2
  assert "exists" in capsys.readouterr().err
  # the run's own files are never the output, even with --force; a missing directory
  # or a directory as --out is said before anything runs
  before = open(os.path.join(out, "probes.csv")).read()
  for own in ("probes.csv", "config.toml", os.path.join("snapshots", "part_000000.h5")):
    assert cli.main(["measure", out, "--out", os.path.join(out, own), "--force"]) == 2
    assert "one of the run's own files" in capsys.readouterr().err
  assert open(os.path.join(out, "probes.csv")).read() == before
  assert cli.main(["measure", out, "--out", str(tmp_path / "missing" / "m.csv")]) == 2
  assert "its directory does not exist" in capsys.readouterr().err
  assert cli.main(["measure", out, "--out", str(tmp_path), "--force"]) == 2
  assert "is a directory" in capsys.readouterr().err
  assert cli.main(["measure", str(tmp_path / "nonexistent")]) == 2    # not its --out
  assert "holds no probes.csv: is it a run directory?" in capsys.readouterr().err
  bad = tmp_path / "physics.toml"
  bad.write_text("[physics]\ndelta = 0.05\n")
  assert cli.main(["measure", out, "--with", str(bad), "--out", str(tmp_path / "b.csv")]) == 2
  err = capsys.readouterr().err
  assert "physics.delta" in err and "[probes] only" in err
  empty = tmp_path / "nosnap"
  empty.mkdir()
  for name in (output.CONFIG, output.PROBES):
    (empty / name).write_text(open(os.path.join(out, name)).read())
  assert cli.main(["measure", str(empty)]) == 2
  assert "holds no snapshots" in capsys.readouterr().err
  assert not (empty / "measure.csv").exists()


@pytest.mark.parametrize("extra, message", [
    (["--iters", "-1"], "error: --iters: the gradient stage's Adam steps: must be 1 to "
                        "100000, got -1\n"),
    (["--iters", "0"], "error: --iters: the gradient stage's Adam steps: must be 1 to "
                       "100000, got 0\n"),
    (["--lr", "nan"], "error: --lr: Adam's learning rate: must be a positive number, "
                      "got nan\n"),
    (["--lr", "0"], "error: --lr: Adam's learning rate: must be a positive number, got "
                    "0.0\n")])
def test_calibrate_refuses_bad_options_before_any_forward_run(extra, message, capsys):
  """Before 2026-12-25 (fortieth session) --iters -1 ran the whole gradient stage and
  ended in a traceback (min() of no iterations)."""
  scene = os.path.join(ROOT, "configs", "zhou1999_two_phase.toml")
  assert cli.calibrate_main([scene, "--data", "buchner-P1", *extra]) == 2
  assert capsys.readouterr().err == message


def test_calibrate_refuses_an_out_that_is_a_file(tmp_path, capsys):
  afile = tmp_path / "afile"
  afile.write_text("kept")
  scene = os.path.join(ROOT, "configs", "zhou1999_two_phase.toml")
  assert cli.calibrate_main([scene, "--data", "buchner-P1", "--out", str(afile)]) == 2
  assert capsys.readouterr().err == (f"error: --out: {afile} is a file, not a directory: "
                                     "choose another --out\n")
  assert afile.read_text() == "kept"
