"""plots.plot_run on run directories the driver could leave behind (written by
helpers.write_run_dir, no snapshots: no simulation, a few figures each): a compare run
without some of the run's probes, a wavemaker run too short for its waves, and damaged
directories (the figures of a whole run: tests/test_cli.py)."""
from __future__ import annotations

import os

import numpy as np
import pytest

from sph2p_jax import cli, plots
from sph2p_jax.io import config
from helpers import write_run_dir

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
T = np.arange(1, 101) * 0.01                  # [s] 100 rows, to 1 s


def _zhou_run(path, probes=None):
  """A run directory of configs/zhou1999_single_phase.toml to 1 s, its probes only those
  named in ``probes`` (kind -> names; all of the config's where None), each series a
  ramp in t."""
  cfg = config.load_scene(os.path.join(ROOT, "configs", "zhou1999_single_phase.toml"))
  if probes is not None:
    cfg["probes"] = {k: [p for p in v if p["name"] in probes.get(k, ())]
                     if isinstance(v, list) else v for k, v in cfg["probes"].items()}
  names = [p["name"] for v in cfg["probes"].values() if isinstance(v, list) for p in v]
  write_run_dir(path, config.to_toml(cfg), T, {n: 1e3 * T for n in names},
                {"status": "completed"})
  return str(path)


def _drawn(monkeypatch):
  """figure file name -> the legend labels of each of its panels, as _save saves them."""
  drawn, save = {}, plots._save

  def record(fig, path):
    drawn[os.path.basename(path)] = [[line.get_label() for line in ax.lines]
                                     for ax in fig.axes]
    return save(fig, path)
  monkeypatch.setattr(plots, "_save", record)
  return drawn


def test_a_compare_run_without_some_probes_is_drawn_where_it_has_them(tmp_path,
                                                                       monkeypatch):
  """--compare with a run holding only P030 and H1 of the run's probes: the pressure
  figure (at P) and the wall's p* panels at 6, 60 and 160 mm draw the run alone, the
  panel at 30 mm both; the compare run, without Lobovsky's sensors, is left out of his."""
  a = _zhou_run(tmp_path / "a")
  b = _zhou_run(tmp_path / "b", {"pressure": ["P030"], "level": ["H1"]})
  drawn = _drawn(monkeypatch)
  files = plots.plot_run(a, compare=b)
  assert [os.path.basename(f) for f in files] == [
      "pressure.png", "levels.png", "wall_pressure.png", "lobovsky.png"]
  assert all(os.path.getsize(f) > 0 for f in files) and files.skipped == {}

  def runs(name):
    """(lines of a, lines of b) in each panel of a figure."""
    return [tuple(sum(label.startswith(r + " (") for label in panel) for r in "ab")
            for panel in drawn[name]]
  assert runs("pressure.png") == [(2, 0)]           # P and P_D90 (its sensor face) of a
  assert runs("wall_pressure.png") == [(1, 0), (1, 1), (1, 0), (1, 0)]  # 6, 30, 60, 160 mm
  assert runs("lobovsky.png") == [(1, 0)] * 3         # 3 of his sensors at the probes

def test_a_wavemaker_run_too_short_for_its_waves_skips_waves_png_and_says_why(
    tmp_path, capsys):
  """configs/piston_waves.toml's gauges to 0.3 s: levels.png is drawn, waves.png is not,
  and ``skipped`` says why in the line `metrics DIR` prints as its error."""
  cfg = config.load_scene(os.path.join(ROOT, "configs", "piston_waves.toml"))
  d = str(tmp_path / "w")
  t = T[:30]
  write_run_dir(d, config.to_toml(cfg), t,
                {g["name"]: np.full(t.shape, 0.3) for g in cfg["probes"]["level"]},
                {"status": "completed"})
  files = plots.plot_run(d)
  assert files == [os.path.join(d, "figures", "levels.png")]
  assert sorted(os.listdir(os.path.join(d, "figures"))) == ["levels.png"]
  why = ("gauge W1, 1.00 m from the paddle: its waves are read from 3.30 s (two periods "
         "after the theory's front) to 0.30 s, less than a period of 1.2 s: run the scene "
         "longer (time.t_end) or read a gauge nearer the paddle")
  assert files.skipped == {"waves.png": why}
  assert cli.main(["metrics", d]) == 2
  assert capsys.readouterr().err == f"error: {why}\n"


def test_a_damaged_run_directory_raises_plot_error_naming_the_file(tmp_path, capsys):
  """A config.toml that is not TOML, as `metrics DIR` says it, and a probes.csv without
  the column of a probe its config names: PlotError, one line, nothing drawn."""
  d = _zhou_run(tmp_path / "bad")
  path = os.path.join(d, "config.toml")
  with open(path, "a") as f:
    f.write("[scene\n")
  with pytest.raises(plots.PlotError) as err:
    plots.plot_run(d)
  message = str(err.value)
  assert isinstance(err.value, ValueError) and "\n" not in message
  assert message.startswith(f"{path} is not valid TOML: ")
  assert cli.main(["metrics", d]) == 2
  assert capsys.readouterr().err == f"error: {d}: {message}\n"
  assert not os.path.exists(os.path.join(d, "figures"))

  d = _zhou_run(tmp_path / "cut")
  probes = os.path.join(d, "probes.csv")
  rows = [line.split(",") for line in open(probes).read().splitlines()]
  gone = [rows[0].index("P"), rows[0].index("runup")]
  with open(probes, "w") as f:
    f.write("\n".join(",".join(c for i, c in enumerate(r) if i not in gone) for r in rows) + "\n")
  with pytest.raises(plots.PlotError, match="^" + probes + " has no column 'P', 'runup': "
                     "config.toml names those probes$"):
    plots.plot_run(d)
  with pytest.raises(plots.PlotError, match="probes.csv has no column 'P'"):
    plots.plot_run(_zhou_run(tmp_path / "a"), compare=d)
  assert not os.path.exists(os.path.join(d, "figures"))
