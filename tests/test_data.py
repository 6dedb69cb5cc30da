"""The shipped MARIN / Zhou (1999) / Buchner (2002) data sets and the CSV loaders."""
from __future__ import annotations

import importlib.resources
import math

import numpy as np
import pytest

from sph2p_jax.io import data

RHO_G_H = data.RHO_WATER * data.G * data.H_COLUMN    # 5886 Pa


def _raw_rows(name):
  """The numeric rows of a shipped file, read independently of data._read."""
  text = (importlib.resources.files("sph2p_jax.io") / "data" / data.FILES[name]).read_text()
  rows = [l for l in text.splitlines() if l.strip() and not l.startswith("#")][1:]
  return np.array([[float(c) for c in r.split(",")] for r in rows])


@pytest.mark.parametrize("name", sorted(data.FILES))
def test_every_data_set_loads(name):
  s = data.load(name)
  assert s.name == name
  assert s.t.shape == s.value.shape and s.t.ndim == 1
  assert s.t.size >= (9 if name in data.FRONT_WIDTH else 40)   # the fronts: 9-15 points
  assert np.all(np.isfinite(s.t)) and np.all(np.isfinite(s.value))
  assert np.all(np.diff(s.t) >= 0), "time must be non-decreasing"
  assert s.t[0] >= 0.0
  assert s.unit == ("m" if name.startswith("zhou-H") or name in data.FRONT_WIDTH else "Pa")


@pytest.mark.parametrize("name,rows", [("buchner-P1", 98), ("buchner-P2", 47)])
def test_buchner_row_counts_match_the_readme(name, rows):
  assert data.load(name).t.size == rows


@pytest.mark.parametrize("name", ["zhou-P", "zhou-H1", "zhou-H2"])
def test_zhou_time_is_shifted_by_the_release_time(name):
  raw = _raw_rows(name)
  s = data.load(name)
  keep = raw[:, 0] - data.ZHOU_RELEASE_TIME >= 0.0
  assert s.t.size == keep.sum()
  assert s.t.size < raw.shape[0]          # the raw axis starts before the release
  np.testing.assert_allclose(s.t, raw[keep, 0] - data.ZHOU_RELEASE_TIME, rtol=0, atol=1e-12)
  np.testing.assert_array_equal(s.value, raw[keep, 1])
  assert s.t[0] >= 0.0
  assert raw[0, 0] < data.ZHOU_RELEASE_TIME


def test_zhou_release_time_constant():
  assert data.ZHOU_RELEASE_TIME == pytest.approx(3.41)
  # the pressure rise (first sample above 2 kPa) then comes at t* = t sqrt(g/H) ~ 2.5,
  # aligned with Buchner's P1
  z = data.load("zhou-P")
  t_rise = z.t[np.argmax(z.value > 2000.0)]
  assert data.nondimensional_time(t_rise) == pytest.approx(2.5, abs=0.2)


def test_zhou_pressure_second_peak():
  z = data.load("zhou-P")
  k = np.argmax(z.value)
  assert z.value[k] == pytest.approx(5060.0, rel=0.02)                 # ~5.06 kPa
  assert z.t[k] == pytest.approx(4.88 - data.ZHOU_RELEASE_TIME, abs=0.03)


def test_buchner_p1_peak_about_086_rho_g_h():
  b = data.load("buchner-P1")
  k = np.argmax(b.value)
  assert b.value[k] == pytest.approx(0.86 * RHO_G_H, rel=0.10)
  assert data.nondimensional_time(b.t[k]) == pytest.approx(5.9, abs=0.3)


def test_buchner_scaling_to_si():
  raw = _raw_rows("buchner-P1")
  b = data.load("buchner-P1")
  np.testing.assert_allclose(b.t, raw[:, 0] * math.sqrt(0.6 / 9.81), rtol=1e-12)
  np.testing.assert_allclose(b.value, raw[:, 1] * 1000.0 * 9.81 * 0.6, rtol=1e-12)
  np.testing.assert_allclose(data.nondimensional_time(b.t), raw[:, 0], rtol=1e-12)


def test_water_levels_are_physical():
  for name in ("zhou-H1", "zhou-H2"):
    s = data.load(name)
    assert -0.01 < s.value.min() and s.value.max() < data.H_COLUMN, name
    assert s.value.max() > 0.05, name


@pytest.mark.parametrize("name", sorted(data.FILES))
def test_license_header_is_kept(name):
  s = data.load(name)
  assert s.header and all(h.startswith("#") for h in s.header)
  assert any("License" in h for h in s.header)
  assert any("Source:" in h for h in s.header)
  assert data.FILES[name] in s.header[0]
  licence = ("GPL-3.0" if name.startswith("zhou") else
             "BSD 3-Clause" if name.startswith(("lobovsky", "martinmoyce", "koshizukaoka"))
             else "MIT")
  assert any(licence in h for h in s.header if "License" in h)


def test_unknown_name_raises_with_the_list_of_names():
  with pytest.raises(data.DataError) as info:
    data.load("zhou-H3")
  msg = str(info.value)
  assert "unknown data set 'zhou-H3'" in msg
  for name in data.FILES:
    assert repr(name) in msg
  assert isinstance(info.value, FileNotFoundError)


def _csv(tmp_path, text, name="probes.csv"):
  path = tmp_path / name
  path.write_text(text)
  return str(path)


def test_load_csv_reads_a_column(tmp_path):
  path = _csv(tmp_path, "# a comment\nt,P,H1\n0.1,10.0,0.5\n0.2,20.0,0.25\n0.3,30.0,0.125\n")
  s = data.load_csv(path, "H1")
  np.testing.assert_array_equal(s.t, [0.1, 0.2, 0.3])
  np.testing.assert_array_equal(s.value, [0.5, 0.25, 0.125])
  assert s.name == "H1" and s.header == ("# a comment",)


def test_load_csv_missing_column(tmp_path):
  path = _csv(tmp_path, "t,P\n0.1,1.0\n0.2,2.0\n")
  with pytest.raises(data.DataError) as info:
    data.load_csv(path, "H1")
  assert str(info.value) == f"{path}: no column 'H1' (columns: ['t', 'P'])"


def test_load_csv_without_t_column(tmp_path):
  path = _csv(tmp_path, "time,P\n0.1,1.0\n0.2,2.0\n")
  with pytest.raises(data.DataError, match=r"no 't' column"):
    data.load_csv(path, "P")


def test_load_csv_missing_file(tmp_path):
  path = str(tmp_path / "absent.csv")
  with pytest.raises(data.DataError, match="cannot read data file .*absent.csv"):
    data.load_csv(path, "P")


@pytest.mark.parametrize("text,match", [
    ("t,P\n0.1,1.0\n0.2,abc\n", "non-numeric data row"),
    ("t,P\n0.1,1.0\n", "needs at least two data rows"),
    ("t,P\n", "needs at least two data rows"),
    ("# only a header\n", "no data rows"),
])
def test_load_csv_malformed(tmp_path, text, match):
  with pytest.raises(data.DataError, match=match):
    data.load_csv(_csv(tmp_path, text), "P")


def test_a_row_of_another_width_than_the_header_names_its_line(tmp_path):
  """A row with fewer (or more) values than the header has columns is refused with its
  line number in the file (comments and blank lines counted), not an IndexError."""
  path = _csv(tmp_path, "t,X,P\n0.01,1.0\n0.02,2.0\n", name="two.csv")
  with pytest.raises(data.DataError) as info:
    data.load_csv(path, "P")
  assert str(info.value) == (f"{path}: line 2 has 2 values where the header (line 1) has "
                             "3 columns ['t', 'X', 'P']")
  path = _csv(tmp_path, "# source\n\nt,P\n0.01,1.0\n0.02,2.0,7.0\n0.03,3.0\n")
  with pytest.raises(data.DataError, match=r"probes.csv: line 5 has 3 values where the "
                                           r"header \(line 3\) has 2 columns"):
    data.load_csv(path, "P")
  with pytest.raises(data.DataError) as info:
    data.load_csv(_csv(tmp_path, "t,P\n0.1,1.0\n0.2,abc\n"), "P")
  assert str(info.value).endswith("probes.csv: line 3: non-numeric data row '0.2,abc'")


def test_a_last_line_cut_short_by_a_kill_is_skipped_as_a_runs_readers_do(tmp_path):
  """A run's probes.csv grows a flushed row at a time: a kill leaves at most its last
  line cut short, without its newline (io/output.py), and load_csv skips it as
  output.read_probes does. A whole last row without a newline is kept; a short row that
  ends with its newline was written so, and is refused."""
  from sph2p_jax.io import output
  whole = "t,P,H1\n0.1,10.0,0.5\n0.2,20.0,0.25\n"
  for cut in ("0.3,30.0", "0.3,3", "0.3,"):
    path = _csv(tmp_path, whole + cut)
    np.testing.assert_array_equal(data.load_csv(path, "P").value, [10.0, 20.0])
    np.testing.assert_array_equal(output.read_table(path)["P"], [10.0, 20.0])
  np.testing.assert_array_equal(data.load_csv(_csv(tmp_path, whole + "0.3,30.0,0.125"),
                                              "P").value, [10.0, 20.0, 30.0])
  with pytest.raises(data.DataError, match="line 4 has 2 values"):
    data.load_csv(_csv(tmp_path, whole + "0.3,30.0\n"), "P")
  with pytest.raises(data.DataError, match="needs at least two data rows"):
    data.load_csv(_csv(tmp_path, "t,P\n0.1,1.0\n0.2,"), "P")


@pytest.mark.parametrize("text,message", [
    ("t,P\n0.01,1.0\n0.02,nan\n0.03,inf\n",
     "column 'P' is not finite (nan) at t = 0.02 s (line 3)"),
    ("# a comment\nt,P\n0.01,1.0\n0.02,2.0\n0.03,-inf\n",
     "column 'P' is not finite (-inf) at t = 0.03 s (line 5)"),
    ("t,P\n0.01,1.0\nnan,2.0\n0.03,3.0\n", "column 't' is not finite (nan) at line 3"),
    ("t,P\n0.01,1.0\n0.02,2.0\ninf,nan\n", "column 't' is not finite (inf) at line 4"),
])
def test_load_csv_refuses_non_finite_data_when_asked(tmp_path, text, message):
  """finite=True (the calibration's reference): the first t or value of the column that
  is not a finite number, with its t and line; without it the numbers are read as they
  are (a run's probes.csv may hold NaN in a probe that was never wetted)."""
  path = _csv(tmp_path, text, name="p.csv")
  with pytest.raises(data.DataError) as info:
    data.load_csv(path, "P", finite=True)
  assert str(info.value) == (f"{path}: {message}: the data to fit must be finite numbers; "
                             "fix or remove that row")
  s = data.load_csv(path, "P")                           # read as they are
  assert len(s.t) == 3 and not (np.isfinite(s.t).all() and np.isfinite(s.value).all())


def test_a_runs_probes_csv_with_nan_in_another_probe_reads_finite(tmp_path):
  """NaN in one probe of a run directory's probes.csv does not stop another probe's
  series being read as finite data, nor the run's own readers."""
  from helpers import write_run_dir
  from sph2p_jax.io import output
  t = [0.01, 0.02, 0.03]
  write_run_dir(str(tmp_path / "run"), "", t, {"P": [1.0, 2.0, 3.0],
                                                "H1": [math.nan, 0.2, math.nan]}, {})
  s = data.load_csv(str(tmp_path / "run" / "probes.csv"), "P", finite=True)
  np.testing.assert_array_equal(s.t, t)
  np.testing.assert_array_equal(s.value, [1.0, 2.0, 3.0])
  assert np.isnan(output.read_probes(str(tmp_path / "run"))["H1"]).sum() == 2
  with pytest.raises(data.DataError, match="column 'H1' is not finite \\(nan\\) at t = 0.01 s"):
    data.load_csv(str(tmp_path / "run" / "probes.csv"), "H1", finite=True)


REFERENCE = ["trixi-H400-P006", "trixi-H400-P030", "trixi-H400-P060", "trixi-H400-P160"]


def test_the_simulated_reference_series_share_one_uniform_clock_and_start_dry():
  series = [data.load(n) for n in REFERENCE]
  for s in series[1:]:
    np.testing.assert_array_equal(s.t, series[0].t)
  t_star = data.nondimensional_time(series[0].t)
  np.testing.assert_allclose(np.diff(t_star), 0.01, rtol=0, atol=1e-4)
  assert t_star[-1] == pytest.approx(7.0, abs=0.01)
  for s in series:                       # no water at the impact wall before t* = 2.3
    assert np.all(s.value[t_star < 2.3] == 0.0)
  assert sorted(data.REFERENCE_SENSOR_HEIGHT) == sorted(REFERENCE)
  assert data.REFERENCE_SENSOR_HEIGHT["trixi-H400-P160"] == 0.16   # = P


def test_the_simulated_reference_reads_a_flow_that_hits_the_floor_first():
  p = {n: data.load(n) for n in REFERENCE}
  t_star = data.nondimensional_time(p[REFERENCE[0]].t)
  first = {n: t_star[np.argmax(s.value > 0.3 * RHO_G_H)] for n, s in p.items()}
  # the tongue reaches the 6 mm sensor first and the 160 mm one last (p* > 0.3; P reads
  # a single acoustic spike of 0.1 at t* 2.46, before any water)
  assert first["trixi-H400-P006"] < first["trixi-H400-P060"] < first["trixi-H400-P160"]
  assert first["trixi-H400-P006"] == pytest.approx(2.36, abs=0.02)
  assert first["trixi-H400-P160"] > 3.0
  # over the plateau the pressure falls with height, about hydrostatically or faster
  w = (t_star >= 3.5) & (t_star <= 5.5)
  mean = [np.mean(p[n].value[w]) / RHO_G_H for n in REFERENCE]
  assert mean[0] > mean[1] > mean[2] > mean[3]
  assert mean[0] - mean[3] > (0.16 - 0.006) / data.H_COLUMN


def test_the_second_simulated_reference_at_P_agrees_with_the_first_not_the_experiment():
  """De Courcy et al. (2024)'s incompressible delta-SPH at H/400 (data.DECOURCY_P), another
  method than this solver's family: shipped sorted in time, in SI units; at P it agrees with
  TrixiParticles' WCSPH H/400 to 0.074 in p* over t* in [2.2, 7] and, as it, misses
  Buchner's P1 by 0.33 (the plateau 0.40 against the experiment's 0.54)."""
  from sph2p_jax.measure import metrics
  dc, wc, exp = (data.load(n) for n in (data.DECOURCY_P, "trixi-H400-P160", "buchner-P1"))
  t = data.nondimensional_time(dc.t)
  assert np.all(np.diff(t) >= 0) and t[0] == pytest.approx(2.465, abs=1e-3)
  assert t[-1] == pytest.approx(7.02, abs=0.01) and dc.unit == "Pa" and len(t) == 496
  # dry before the water's arrival (as the WCSPH run is), so that it spans the window
  t, p = np.concatenate([[0.0], t]), np.concatenate([[0.0], dc.value / RHO_G_H])
  star = lambda s: (data.nondimensional_time(s.t), s.value / RHO_G_H)
  # at the WCSPH run's uniform samples (every 0.01 t*)
  assert metrics.rmse_against(t, p, *star(wc), (2.2, 7.0)) == pytest.approx(0.074, abs=0.002)
  # at its own points averaged in bins of 0.01 t* (metrics.BINNED_REFERENCE: they lie
  # unevenly), the WCSPH run against it
  assert metrics.reference_rmse(wc.t, wc.value, data.DECOURCY_P) == pytest.approx(0.088, abs=0.002)
  m = metrics.p_star_metrics(t, p, *star(exp))
  assert m["plateau_p_star"] == pytest.approx(0.399, abs=0.002)
  assert m["impact_t_star"] == pytest.approx(2.81, abs=0.01)
  assert m["rmse_p_star_2.2_7"] == pytest.approx(0.330, abs=0.002)
