"""The benchmark suite's budget (benchmarks/run.py): the gpu suite is the one command a lent
GPU runs (10 minutes a command), so what it measured must be on file when its time is up."""
from __future__ import annotations

import json
import os
import time

import pytest

from benchmarks import common
from benchmarks import run as bench


def test_budget_rings_inside_its_block_and_not_after():
  budget = bench.Budget(0.3)
  t0 = time.monotonic()
  with pytest.raises(bench.Deadline):
    with budget.armed():
      while time.monotonic() - t0 < 5.0:
        time.sleep(0.01)
  assert 0.25 < time.monotonic() - t0 < 2.0 and budget.spent()
  time.sleep(0.05)                                  # disarmed: nothing rings later
  assert bench.NO_BUDGET.left() == float("inf") and not bench.NO_BUDGET.spent()
  with bench.NO_BUDGET.armed():
    time.sleep(0.01)


def test_a_dropped_deadline_rings_again_and_none_rings_while_one_is_handled():
  """A Deadline raised inside a weakref callback is dropped by Python (the growth size
  that ran to its end): the alarm rings again RERING_S later; a run closing its files
  after the first (a finally clause) is not cut short by a second."""
  t0, dropped, closed = time.monotonic(), [], []
  with pytest.raises(bench.Deadline):
    with bench.Budget(0.2).armed():
      while time.monotonic() - t0 < 5.0:
        try:
          time.sleep(0.01)
        except bench.Deadline:                     # what "Exception ignored in" does
          if dropped:
            raise
          dropped.append(time.monotonic() - t0)
  assert 0.15 < dropped[0] < 0.6 and 0.15 + bench.Budget.RERING_S < time.monotonic() - t0 < 2.5
  t0 = time.monotonic()
  with pytest.raises(bench.Deadline):
    with bench.Budget(0.1).armed():
      try:
        while time.monotonic() - t0 < 5.0:
          time.sleep(0.01)
      finally:
        time.sleep(1.2)                            # longer than RERING_S: no second ring
        closed.append(time.monotonic() - t0)
  assert closed and closed[0] > 1.2


def test_a_run_going_at_the_deadline_is_recorded_and_the_rest_skipped(tmp_path, monkeypatch):
  """The gpu suite's accuracy section with a 6 s budget on the Zhou scene run to t = 30 s
  (a minute and more at dp 0.1 on the 2-core CPU; at 1.75 s a run with a warm compile
  cache finished inside 6 s): the first whole run is stopped and on file as it stands,
  the second skipped; the figure is drawn from what is on file."""
  from sph2p_jax.io import config
  long_scene = tmp_path / "zhou_30s.toml"
  long_scene.write_text(config.to_toml(config.load_scene(bench.ZHOU_TWO_PHASE, ["time.t_end=30"])))
  monkeypatch.setattr(bench, "ZHOU_TWO_PHASE", str(long_scene))
  monkeypatch.setattr(common, "ROOT", str(tmp_path))           # results under tmp_path
  monkeypatch.setitem(bench.SUITES, "gpu", dict(bench.SUITES["gpu"], accuracy_dp=[0.1, 0.08]))
  assert bench.main(["--suite", "gpu", "--only", "accuracy", "--budget", "6"]) == 0
  (path,) = [os.path.join(tmp_path, "benchmarks", "results", f)
             for f in os.listdir(tmp_path / "benchmarks" / "results") if f.endswith(".json")]
  assert os.path.exists(path.replace(".json", ".png"))
  first, second = json.load(open(path))["accuracy"]
  assert first["status"] == "interrupted" and first["dp"] == 0.1, first
  assert 0.0 <= first["t_reached_s"] < 30.0 and first["steps"] >= 0
  if first["t_reached_s"] > 0:
    assert first["wall_s_per_sim_s"] == pytest.approx(first["run_s"] / first["t_reached_s"])
  assert second["status"] == "skipped" and second["dp"] == 0.08


def test_growth_records_each_size_with_its_bandwidth_estimate_and_skips_past_the_budget():
  out, kept = {}, []
  bench.growth({"growth_dp": [0.1]}, out, lambda: kept.append(1))
  (rec,) = out["records"]
  assert kept == [1] and rec["dp"] == 0.1 and rec["healthy"]
  assert rec["pair_slots"] >= rec["stored_pairs"] > 0
  assert rec["slot_bytes_per_s"] == pytest.approx(
      common.SLOT_BYTES * rec["pair_slots"] / rec["s_per_step"])
  assert rec["bandwidth_fraction_floor"] is None                 # the CPU has no listed peak
  assert common.bandwidth_fraction(1000, 1e-6, "NVIDIA H100 80GB HBM3")[1] == pytest.approx(
      60 * 1000 / 1e-6 / 3.35e12)
  assert common.peak_bandwidth("NVIDIA H100 PCIe") == 2.0e12
  assert common.peak_bandwidth("NVIDIA H200") == 4.8e12
  bench.growth({"growth_dp": [0.1, 0.05]}, out, budget=bench.Budget(0))
  assert out["skipped_dp"] == [0.1, 0.05] and len(out["records"]) == 1
  bench.growth({"growth_dp": [0.01]}, out, budget=bench.Budget(0.5))   # 35,640 particles
  assert out["interrupted_dp"] == [0.01] and len(out["records"]) == 1


def test_machine_records_the_vector_extensions():
  """A result names the vector instruction sets its host has (the fast-math gain on the
  soft air moved from 2.2-3.1x to 1.2-1.4x between two hosts both reported as "AMD
  EPYC"), read from /proc/cpuinfo's flags (x86) or Features (Arm) line, in VECTOR_FLAGS'
  order; none where there is no such line."""
  x86 = "processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse4_2 avx fma avx2 popcnt\n"
  assert common.vector_extensions(x86) == ["sse4_2", "avx", "avx2", "fma"]
  arm = "processor\t: 0\nFeatures\t: fp asimd evtstrm sve\n"
  assert common.vector_extensions(arm) == ["asimd", "sve"]
  assert common.vector_extensions("") == []
  m = common.machine()
  assert isinstance(m["vector_extensions"], list) and m["cores"] >= 1
  if os.path.exists("/proc/cpuinfo") and "avx2" in open("/proc/cpuinfo").read():
    assert "avx2" in m["vector_extensions"]


def test_rows_benchmark_takes_the_median_of_each_setting_and_draws_it(tmp_path):
  from benchmarks import rows
  recs = [{"scene": name, "fluid_rows_only": r, "s_per_step": s}
          for name in rows.SCENES for r, ss in ((False, (3e-3, 5e-3, 4e-3)),
                                                 (True, (2e-3, 2.5e-3, 9e-3)))
          for s in ss]
  s = rows.summary(recs)
  assert set(s) == set(rows.SCENES)
  one = s["single-phase"]
  assert (one["all_rows_ms"], one["fluid_rows_ms"]) == pytest.approx((4.0, 2.5))
  assert one["ratio"] == pytest.approx(0.625)
  from sph2p_jax.io import config
  soft = config.load_scene(common.ZHOU_TWO_PHASE, *rows.SCENES["two-phase, soft air"])
  assert (soft["physics"]["pressure_form"], soft["physics"]["c_air_ratio"]) == ("impedance", 1.0)
  png = tmp_path / "rows.png"
  rows.figure({"summary": s, "dp": 0.02, "machine": {"cpu": "test"}}, str(png))
  assert png.stat().st_size > 5000


def test_rebuild_cost_takes_the_median_of_each_method_and_draws_it(tmp_path):
  from benchmarks import rebuild_cost as rc
  recs = [{"dp": dp, "scene": name, "particles": n, "rhs_ms": rhs,
           "sorted_cells_rebuild_ms": a, "cell_list_rebuild_ms": b}
          for dp, n in ((0.04, 2904), (0.02, 9802)) for name in rc.SCENES
          for rhs, a, b in ((10.0, 9.0, 40.0), (12.0, 30.0, 48.0), (11.0, 10.0, 44.0))]
  s = rc.summary(recs)
  assert [(r["dp"], r["scene"]) for r in s] == [(dp, n) for dp in (0.04, 0.02) for n in rc.SCENES]
  one = s[0]
  assert (one["rhs_ms"], one["sorted_cells_rebuild_ms"], one["cell_list_rebuild_ms"]) == (
      pytest.approx(11.0), pytest.approx(10.0), pytest.approx(44.0))
  assert one["sorted_cells_rebuild_over_rhs"] == pytest.approx(10.0 / 11.0)
  assert one["speedup"] == pytest.approx(4.4)
  png = tmp_path / "rebuild_cost.png"
  rc.figure({"summary": s, "machine": {"cpu": "test"}}, str(png))
  assert png.stat().st_size > 5000


def test_speed_accuracy_draws_each_label_as_a_line_and_refuses_an_unfinished_run(tmp_path):
  from benchmarks import speed_accuracy as sa
  recs = [{"label": lab, "dp": dp, "particle_steps_per_sim_s": c, "rmse_p_star_2.2_5.5": e,
           "vs_sph_H400_P": None if lab == "b" else e / 2, "wall_s_per_sim_s": c / 1e6}
          for lab, pts in (("a", ((0.04, 1e8, 0.3), (0.02, 1e9, 0.32))),
                           ("b", ((0.04, 2e7, 0.33),)))
          for dp, c, e in pts]
  png = tmp_path / "sa.png"
  sa.figure(recs, str(png))
  assert png.stat().st_size > 5000
  sa.figure(recs, str(tmp_path / "wall.png"), cost="wall")        # the other cost axis
  assert (tmp_path / "wall.png").stat().st_size > 5000
  run = tmp_path / "run"
  run.mkdir()
  (run / "summary.json").write_text(json.dumps({"status": "unstable"}))
  with pytest.raises(ValueError, match="did not complete"):
    sa.record("x", str(run))


def test_speed_accuracy_command_line_names_what_is_wrong_in_one_line(tmp_path, capsys):
  """LABEL=RUN_DIR splits at the last "=" (a label may hold one); a directory without
  summary.json, or an unfinished run, ends in argparse's one-line error (exit 2)."""
  from benchmarks import speed_accuracy as sa
  run = tmp_path / "run"
  run.mkdir()
  for argv, words in ((["label = 0.6 m=" + str(tmp_path / "none")], "holds no summary.json"),
                      (["nolabel"], "give LABEL=RUN_DIR")):
    with pytest.raises(SystemExit) as info:
      sa.main(argv)
    assert info.value.code == 2 and words in capsys.readouterr().err
  (run / "summary.json").write_text(json.dumps({"status": "unstable"}))
  with pytest.raises(SystemExit):
    sa.main([f"a = b={run}"])
  err = capsys.readouterr().err
  assert "did not complete (unstable)" in err and str(run) in err


def test_pair_loop_times_the_programs_kernels_from_the_trace_and_keeps_the_best_round(tmp_path):
  from benchmarks import pair_loop as pl
  hlo = ("HloModule m\n\nfused { ... }\n\nENTRY %main (a: f32[4]) -> f32[4] {\n"
         "  %a = f32[4]{0} parameter(0)\n  %select_reduce_fusion = f32[4]{0} fusion(%a)\n"
         "  ROOT %wrapped_reduce-window.1 = f32[4]{0} fusion(%select_reduce_fusion)\n}\n")
  names = pl.kernel_names(hlo)
  assert names == {"a", "select_reduce_fusion", "wrapped_reduce-window.1"}
  events = [{"ph": "X", "name": "select_reduce_fusion", "dur": 1500.0},
            {"ph": "X", "name": "select_reduce_fusion", "dur": 500.0},     # a second task
            {"ph": "X", "name": "wrapped_reduce-window.1", "dur": 100.0},
            {"ph": "X", "name": "PjitFunction(<lambda>)", "dur": 9000.0},  # not a kernel
            {"ph": "M", "name": "select_reduce_fusion"}]
  ms = pl.kernel_ms(events, names, calls=2)
  assert ms == {"select_reduce_fusion": pytest.approx(1.0), "wrapped_reduce-window.1": pytest.approx(0.05)}
  recs = [{"dp": 0.02, "variant": v, "round": i, "slots": 1000, "pair_loop": "f",
           "pair_loop_ms": t, "kernels_ms": t + 0.5}
          for i, (a, b) in enumerate(((1.0, 3.0), (2.0, 1.5), (1.2, 2.0)))
          for v, t in (("water only (single-phase)", a), ("two-phase path, no air", b))]
  s = pl.summary(recs)
  assert [r["variant"] for r in s] == ["water only (single-phase)", "two-phase path, no air"]
  assert (s[0]["pair_loop_ms"], s[0]["pair_loop_median_ms"], s[0]["ns_per_slot"]) == (
      pytest.approx(1.0), pytest.approx(1.2), pytest.approx(1000.0))
  assert s[1]["slot_over_water_only"] == pytest.approx(1.5)
  png = tmp_path / "pair_loop.png"
  pl.figure({"summary": s, "dp": 0.02, "machine": {"cpu": "test"}}, str(png))
  assert png.stat().st_size > 5000


def test_pair_loop_reads_a_real_programs_kernels_from_jax_profiler():
  import jax
  import jax.numpy as jnp
  from benchmarks import pair_loop as pl
  fn = jax.jit(lambda x: jnp.sum(jnp.sin(x) ** 2, axis=1))
  x = jnp.ones((512, 64))
  names = pl.kernel_names(fn.lower(x).compile().as_text())
  ms = pl.traced_kernels(fn, (x,), names, calls=3)
  assert ms and set(ms) <= names and all(v > 0.0 for v in ms.values())


def test_fast_math_benchmark_times_both_executables_and_compares_their_end_states(tmp_path):
  from benchmarks import fast_math as fm
  scenes = {"two-phase, real air": fm.SCENES["two-phase, real air"]}
  recs = fm.measure([0.1], rounds=2, steps=16, scenes=scenes)
  (r,) = recs
  assert r["scene"] == "two-phase, real air" and r["particles"] > 100
  assert r["health_causes"] == {"fast": 0, "ieee": 0}
  assert 0.0 < r["fast_ms_per_step"] <= r["fast_ms_per_step_median"]
  assert 0.0 < r["ieee_ms_per_step"] <= r["ieee_ms_per_step_median"]
  assert r["speedup"] == pytest.approx(r["ieee_ms_per_step"] / r["fast_ms_per_step"])
  # two programs (sums in another order: not bit-identical), the same state to round-off
  assert 0.0 < r["max_position_diff_m"] < 1e-5 and r["max_density_diff_rel"] < 1e-4
  png = tmp_path / "fast_math.png"
  fm.figure({"records": recs, "machine": {"cpu": "test"}}, str(png))
  assert png.stat().st_size > 5000


def test_whole_vs_rest_takes_each_states_median_and_refuses_an_unfinished_run(tmp_path):
  """flow / rest is the mean of the flow states' medians over the median from rest (the
  rounds interleaved); whole / rest the whole run's ms per step over that median."""
  from benchmarks import whole_vs_rest as wvr
  states = [{"t": 0.0, "width": 70, "ms_per_step": [2.0, 9.0, 1.0], "rebuilds": [4, 4, 4]},
            {"t": 0.5, "width": 80, "ms_per_step": [3.0, 2.0, 30.0], "rebuilds": [20] * 3},
            {"t": 1.0, "width": 80, "ms_per_step": [4.0, 5.0, 1.0], "rebuilds": [25] * 3}]
  summary = {"status": "completed", "run_s": 6.0, "steps": 2000, "compile_s": 3.0,
             "chunks": 50, "neighbour_rebuilds": 100, "neighbour_reallocations": 1,
             "particles": {"total": 1234},
             "zhou": {"pressure": {"rmse_p_star_2.2_7": 0.25}}}
  r = wvr.record("single", states, summary, str(tmp_path))
  assert r["rest_ms_per_step_median"] == pytest.approx(2.0)
  assert r["flow_ms_per_step_medians"] == pytest.approx([3.0, 4.0])
  assert r["flow_to_rest"] == pytest.approx(3.5 / 2.0)
  assert (r["whole_ms_per_step"], r["whole_to_rest"]) == (pytest.approx(3.0), pytest.approx(1.5))
  assert (r["particles"], r["rmse_p_star_2.2_7"]) == (1234, 0.25)
  png = tmp_path / "wvr.png"
  wvr.figure([r, dict(r, label="other")], str(png))
  assert png.stat().st_size > 5000
  with pytest.raises(ValueError, match="did not complete"):
    wvr.record("single", states, {"status": "unstable"}, str(tmp_path))


def test_whole_vs_rest_command_line_refuses_unknown_scenes(capsys):
  from benchmarks import whole_vs_rest as wvr
  for argv, words in ((["--out", "x", "--only", "single,nope"], "--only takes scenes of"),
                      (["--out", "x", "--rounds", "0"], "--rounds must be at least 1"),
                      (["--out", "x", "--every", "0"], "--every must be positive")):
    with pytest.raises(SystemExit) as info:
      wvr.main(argv)
    assert info.value.code == 2 and words in capsys.readouterr().err


def test_row_groups_benchmark_reads_its_widths_and_draws_both_forms(tmp_path):
  from benchmarks import row_groups as rg
  assert rg.parse_widths("own, 66,96") == ["own", 66, 96]
  for bad, words in (("own,x", "whole number"), ("0", "at least 1"), (",", "at least one")):
    with pytest.raises(ValueError, match=words):
      rg.parse_widths(bad)
  recs = [{"scene": s, "row_width": k, "row_lanes": lanes, "whole_ms_per_step": w,
           "groups_ms_per_step": g}
          for s, lanes in (("two-phase", 8), ("single-phase", None))
          for k, w, g in ((61, 1.6, 1.5), (96, 3.3, 2.0))]
  png = tmp_path / "rg.png"
  rg.figure({"records": recs}, str(png))
  assert png.stat().st_size > 5000


def test_skin_benchmark_averages_its_states_and_counts_steps_per_rebuild(tmp_path, capsys):
  """Per skin: the mean over the flow states of their median (and best) rounds, the steps
  per rebuild over all the rounds; bad --skins and a directory that is no run refused."""
  from benchmarks import skin
  sk = {"skin": 0.2, "width": 72, "particles": 999, "reallocations": 1, "states": [
      {"t": 0.25, "ms_per_step": [3.0, 9.0, 2.0], "rebuilds": [10, 10, 12], "steps": [256] * 3},
      {"t": 0.5, "ms_per_step": [5.0, 4.0, 6.0], "rebuilds": [16, 16, 16], "steps": [256] * 3}]}
  r = skin.record(sk)
  assert r["state_medians_ms_per_step"] == pytest.approx([3.0, 5.0])
  assert r["ms_per_step"] == pytest.approx(4.0) and r["ms_per_step_best"] == pytest.approx(3.0)
  assert r["steps_per_rebuild"] == pytest.approx(6 * 256 / 80)
  assert (r["width"], r["reallocations"], r["skin_h"]) == (72, 1, 0.2)
  png = tmp_path / "skin.png"
  skin.figure([r, dict(r, skin_h=0.3, width=80)], str(png), "test")
  assert png.stat().st_size > 5000
  assert skin.parse_skins("0.1, 0.3") == [0.1, 0.3]
  for bad in ("0.1,x", "0,0.2", ","):
    with pytest.raises(ValueError, match="--skins takes"):
      skin.parse_skins(bad)
  for argv, words in (([str(tmp_path), "--skins", "a"], "--skins takes"),
                      ([str(tmp_path)], "no config.toml"),
                      ([str(tmp_path), "--rounds", "0"], "--rounds must be at least 1")):
    with pytest.raises(SystemExit) as info:
      skin.main(argv)
    assert info.value.code == 2 and words in capsys.readouterr().err



def test_kick_drift_benchmark_times_both_programs_and_draws_them(tmp_path):
  """benchmarks.kick_drift on a coarse scene: both programs timed every round, the
  figure drawn (the timings themselves are the benchmark's, not the test's)."""
  from benchmarks import kick_drift as kd
  rec = kd.measure(0.1, rounds=2, calls=1)
  assert rec["particles"] > 100 and rec["slots"] > rec["particles"]
  assert len(rec["rounds"]["one"]) == len(rec["rounds"]["split"]) == 2
  assert rec["one_ms"] == min(rec["rounds"]["one"]) > 0
  assert rec["ratio"] == pytest.approx(rec["split_ms"] / rec["one_ms"])
  png = tmp_path / "kd.png"
  kd.figure([rec, dict(rec, dp=0.05)], str(png))
  assert png.stat().st_size > 5000


def test_ringing_finds_the_frequency_of_a_known_oscillation_and_refuses_a_non_run(tmp_path, capsys):
  """benchmarks.ringing (docs/validation.md, "What rings at P after t* 5.8"): the spectrum
  peak of a synthetic 7.5 Hz oscillation sampled as probes.csv is (every 0.005 s) is found
  within the padded FFT's bin, its std is the sine's; a directory without config.toml is
  refused with exit 2, named."""
  import numpy as np
  from benchmarks import ringing
  t = np.arange(0.005, 1.75 + 1e-9, 0.005)
  p = 0.3 + 0.2 * np.sin(2 * np.pi * 7.5 * t) + 0.05 * np.sin(2 * np.pi * 2.0 * t)
  std, f = ringing.spectrum_peak(t, p, 1.0, 1.75)
  assert f == pytest.approx(7.5, abs=1 / (8192 * 0.005))
  assert std == pytest.approx(0.2 / np.sqrt(2), rel=0.15)
  with pytest.raises(SystemExit) as stop:
    ringing.main([str(tmp_path)])
  assert stop.value.code == 2 and f"no config.toml): {tmp_path}" in capsys.readouterr().err


def test_timed_steps_counts_the_steps_taken_and_refuses_a_failed_run():
  """benchmarks.common.timed_steps: a step's time is run_s over the steps the state took
  (its counter), and a run that fails a health check raises instead of reporting the
  skipped steps after the failure as steps (before 2026-12-25 it divided by the steps
  asked for, and only a 'healthy' field that nothing read said so)."""
  from sph2p_jax.numerics import health
  rec = common.timed_steps(["scene.dp=0.1", "time.chunk=16"], steps=32)
  assert rec["steps"] == 32 and rec["s_per_step"] == pytest.approx(rec["run_s"] / 32)
  with pytest.raises(health.SimulationUnstable, match="density"):
    common.timed_steps(["scene.dp=0.1", "health.water_band=[0.9999, 1.0001]"], steps=32)
