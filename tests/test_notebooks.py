"""The notebooks run top to bottom at a tiny size (their parameters cell replaced).

Each notebook's first code cell is tagged ``parameters``; the test swaps its source for a
tiny run (the same names, checked), executes the notebook with nbclient on the python3
kernel, and checks that no cell errored, that the notebook's last line was printed, that
its figures exist and what it computed: a check cell appended after the last one prints
the values of given expressions in the kernel (as JSON), which the tests compare with
the physics of the run, the scene file, the loss recomputed from the series, or the
benchmark records they wrote.
"""
from __future__ import annotations

import ast
import json
import math
import os
import tomllib

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NOTEBOOKS = os.path.join(ROOT, "notebooks")
CELL_TIMEOUT = 300   # [s]

TINY = {
    "01_dam_break.ipynb": """
DP = 0.06
T_END = 0.05
EVERY = 0.01
GAS_ALPHA = 0.0
TWO_PHASE = True
""",
    "02_calibration.ipynb": """
DP = 0.04
T_END = 0.04
EVERY = 0.01
TRUE_GAS_ALPHA = 0.3
START_GAS_ALPHA = 0.6
ITERS = 2
LR = 0.1
N_CANDIDATES = 3
PRECISION = "float64"
""",
    "03_speed_vs_accuracy.ipynb": """
RESULTS = {results!r}
COST_KEY = "wall_s_per_sim_s"
ERROR_KEY = "rmse_buchner_P1_Pa"
""",
}

CHECK = """
import json as _json
print("CHECK " + _json.dumps({{_k: eval(_v) for _k, _v in {exprs!r}.items()}}, default=float))
"""


def _names(source: str) -> set[str]:
  return {t.id for node in ast.parse(source).body if isinstance(node, ast.Assign)
          for t in node.targets if isinstance(t, ast.Name)}


def _parameters_cell(nb):
  tagged = [c for c in nb.cells if "parameters" in c.get("metadata", {}).get("tags", [])]
  assert len(tagged) == 1, "a notebook needs exactly one cell tagged 'parameters'"
  code = [c for c in nb.cells if c.cell_type == "code"]
  assert code[0] is tagged[0], "the parameters cell must be the first code cell"
  return tagged[0]


def _stdout(nb) -> str:
  return "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                 for o in c.get("outputs", []) if o.get("output_type") == "stream")


def run_notebook(name: str, params: str, check: dict | None = None, monkeypatch=None):
  """Executes notebooks/NAME with its parameters cell replaced; returns (nb, stdout, values):
  values maps each key of ``check`` to its expression evaluated at the end (JSON)."""
  nb = nbformat.read(os.path.join(NOTEBOOKS, name), as_version=4)
  cell = _parameters_cell(nb)
  assert _names(params) == _names(cell.source), "tiny parameters out of step with the notebook's"
  cell.source = params.strip()
  nb.cells.append(nbformat.v4.new_code_cell(CHECK.format(exprs=dict(check or {}))))
  if monkeypatch is not None:   # the kernel imports the checkout even if it is not installed
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [ROOT] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    monkeypatch.delenv("MPLBACKEND", raising=False)
  client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name="python3",
                                   resources={"metadata": {"path": NOTEBOOKS}})
  try:
    client.execute()
  except nbclient.exceptions.CellExecutionError as err:
    pytest.fail(f"{name}: a cell failed:\n{err}")
  errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
            if o.get("output_type") == "error"]
  assert not errors, f"{name}: {errors[0].get('ename')}: {errors[0].get('evalue')}"
  out = _stdout(nb)
  line = next(l for l in out.splitlines() if l.startswith("CHECK "))
  return nb, out, json.loads(line[len("CHECK "):])


def _images(nb) -> int:
  return sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code"
             for o in c.get("outputs", []))


@pytest.mark.parametrize("name", sorted(TINY))
def test_notebooks_are_stored_without_outputs(name):
  nb = nbformat.read(os.path.join(NOTEBOOKS, name), as_version=4)
  nbformat.validate(nb)
  assert nb.metadata["kernelspec"]["name"] == "python3"
  _parameters_cell(nb)
  for c in nb.cells:
    if c.cell_type == "code":
      assert c.outputs == [] and c.execution_count is None, f"{name}: strip the outputs"


def test_01_dam_break(monkeypatch):
  nb, out, v = run_notebook("01_dam_break.ipynb", TINY["01_dam_break.ipynb"], {
      "figures": "[type(f).__name__ for f in (fig_profiles, fig_pressure, fig_levels)]",
      "times": "sol.times.tolist()", "cause": "int(sol.health.cause)",
      "step": "int(sol.state.step)", "steps": "st.steps",
      "probes": "{k: p.tolist() for k, p in sol.probes.items()}", "pname": "pname",
      "gauges": "gauges", "m": "m",
      "profiles": "[(s['time'], int(np.sum((s['kind'] == 0) & (s['phase'] == 0))), "
                  "float(s['position'][(s['kind'] == 0) & (s['phase'] == 0), 0].max())) "
                  "for _, s in sorted(snapshots.items())]"}, monkeypatch)
  assert v["figures"] == ["Figure"] * 3 and _images(nb) >= 3
  assert "01_dam_break: " in out and "5 instants to t = 0.05 s" in out and "3 profiles" in out
  assert v["times"] == pytest.approx([0.01, 0.02, 0.03, 0.04, 0.05], abs=1e-9)
  assert v["cause"] == 0 and v["step"] == v["steps"] > 100
  assert v["pname"] == "P" and v["gauges"] == {"H1": "zhou-H1", "S1": "zhou-H2"}
  probes = v["probes"]
  assert set(probes) == {"P", "P_D90", "P2", "P006", "P030", "P060", "H1", "S1", "runup", "front"}
  assert all(len(p) == 5 for p in probes.values())
  # 0.05 s after the release the water is 2 m from the impact wall and both gauges:
  # air only at P (pressure noise of tens of Pa), dry gauges, and no metric yet
  assert max(abs(p) for p in probes["P"]) < 200.0
  assert probes["H1"] == probes["S1"] == [0.0] * 5
  assert _no_metric(v["m"])
  # the column (1.2 m x 0.6 m, dp = 0.06: 20 x 10 water particles) starts to slump: its
  # front moves forward, by a few centimetres, and no water particle is lost
  with open(os.path.join(ROOT, "configs", "zhou1999_two_phase.toml"), "rb") as f:
    (block,) = tomllib.load(f)["scene"]["water"]
  n_water = round(block["size"][0] / 0.06) * round(block["size"][1] / 0.06)
  front = probes["front"]
  assert all(b >= a for a, b in zip(front, front[1:])) and front[-1] > front[0] + 0.005
  assert 1.1 < front[0] and front[-1] < 1.3
  assert [t for t, _, _ in v["profiles"]] == pytest.approx([0.02, 0.03, 0.05], abs=1e-9)
  for t, count, x_max in v["profiles"]:           # the snapshot arrays agree with the probe
    assert count == n_water == 200
    assert x_max == pytest.approx(front[round(t / 0.01) - 1], abs=0.01)


def _no_metric(m: dict) -> bool:
  """A zhou_metrics result of a run too short for any metric: every value None."""
  values = [x for k, x in m.items() if k != "pressure"] + list(m["pressure"].values())
  return len(values) > 3 and all(x is None for x in values)


def test_02_calibration(monkeypatch):
  nb, out, v = run_notebook("02_calibration.ipynb", TINY["02_calibration.ipynb"], {
      "figures": "[type(f).__name__ for f in (fig_landscape, fig_fit, fig_series)]",
      "candidates": "candidates.tolist()", "landscape": "[float(x) for x in landscape]",
      "t_data": "t_data.tolist()", "p_data": "p_data.tolist()",
      "before": "np.asarray(before).tolist()", "after": "np.asarray(after).tolist()",
      "history": "[(r['iter'], r['loss'], r['gas_alpha']) for r in history]",
      "best": "best"}, monkeypatch)
  assert v["figures"] == ["Figure"] * 3 and _images(nb) >= 3
  assert "02_calibration: " in out
  summary = json.loads(next(l for l in out.splitlines()
                            if l.startswith("02_calibration: "))[len("02_calibration: "):])
  assert summary["iterations"] == 3                      # ITERS = 2: the start and two steps
  assert summary["landscape_method"].startswith("jax.vmap over 4 candidates")
  assert summary["candidates"] == 4                      # 3 candidates and the truth
  # the data: P at the impact wall, before the water arrives (air, tens of Pa)
  assert v["t_data"] == pytest.approx([0.01, 0.02, 0.03, 0.04], abs=1e-9)
  assert max(abs(p) for p in v["p_data"]) < 1000.0
  # the landscape reproduces the data at the truth (same arithmetic, float64), not elsewhere
  assert v["candidates"] == pytest.approx([0.05, 0.3, 0.525, 1.0])
  # every forward run healthy (an unstable one is scored inf, which the inequalities
  # below would let through)
  assert "unstable" not in out
  assert all(math.isfinite(x) for x in v["landscape"]), v["landscape"]
  assert all(math.isfinite(l) for _, l, _ in v["history"]), v["history"]
  loss = dict(zip(v["candidates"], v["landscape"]))
  # (elsewhere: measured 9.6e-6 at its smallest with real air, the default air since
  # 2026-12-17; above 1e-5 with the paper's equal-B air before)
  assert loss[0.3] < 1e-20 and min(x for a, x in loss.items() if a != 0.3) > 1e-6
  # the losses printed are those of the series shown: mean((P - data) / (rho g H))^2
  scale = 1000.0 * 9.81 * 0.2
  for key, series in (("loss_before", v["before"]), ("loss_after", v["after"])):
    recomputed = sum(((p - d) / scale) ** 2 for p, d in zip(series, v["p_data"])) / 4
    assert summary[key] == pytest.approx(recomputed, rel=1e-9), key
  iters, losses, alphas = zip(*v["history"])
  assert iters == (0, 1, 2) and alphas[0] == summary["gas_alpha_start"] == 0.6
  assert losses[0] == pytest.approx(summary["loss_before"], rel=1e-9)
  assert len(set(alphas)) == 3                          # each Adam step moved gas_alpha
  k = losses.index(min(losses))                          # the best iterate is the fit
  assert v["best"]["gas_alpha"] == alphas[k] == summary["gas_alpha_fit"]
  assert summary["loss_after"] == pytest.approx(losses[k], rel=1e-9)
  assert summary["loss_after"] <= summary["loss_before"]


def _fake_results(d):
  """A benchmark file as a sweep might write it: records nested under a payload."""
  os.makedirs(d, exist_ok=True)
  payload = {"machine": {"device": "cpu", "cores": 2},
             "records": [
                 {"series": "float32", "dp": 0.06, "wall_s_per_sim_s": 20.0,
                  "rmse_buchner_P1_Pa": 2100.0},
                 {"series": "float32", "dp": 0.03, "wall_s_per_sim_s": 160.0,
                  "metrics": {"rmse_buchner_P1_Pa": 1300.0}},
                 {"series": "float64", "dp": 0.06, "wall_s_per_sim_s": 45.0,
                  "rmse_buchner_P1_Pa": 2000.0},
                 {"series": "float64", "dp": 0.02, "wall_s_per_sim_s": 900.0,
                  "rmse_buchner_P1_Pa": None}]}             # no error: counted, not drawn
  with open(os.path.join(d, "quick-cpu2-2026-01-01.json"), "w") as f:
    json.dump(payload, f)
  with open(os.path.join(d, "broken.json"), "w") as f:
    f.write("{not json")


def test_03_speed_vs_accuracy(monkeypatch, tmp_path):
  _fake_results(tmp_path / "results")
  params = TINY["03_speed_vs_accuracy.ipynb"].format(results=str(tmp_path / "results" / "*.json"))
  nb, out, v = run_notebook("03_speed_vs_accuracy.ipynb", params, {
      "records": "records", "read": "read", "fig": "type(fig).__name__",
      "lines": "[(l.get_label(), list(l.get_xdata()), list(l.get_ydata())) "
               "for l in fig.axes[0].lines]"}, monkeypatch)
  assert v["fig"] == "Figure" and _images(nb) >= 1
  assert "03_speed_vs_accuracy: 3 records drawn (4 read) from 1 file(s)" in out, out
  assert "broken.json" in out and v["read"] == ["quick-cpu2-2026-01-01.json"]  # named, skipped
  src = "quick-cpu2-2026-01-01"
  assert v["records"] == [                               # a nested metric is found too
      {"file": src, "series": "float32", "dp": 0.06, "cost": 20.0, "error": 2100.0},
      {"file": src, "series": "float32", "dp": 0.03, "cost": 160.0, "error": 1300.0},
      {"file": src, "series": "float64", "dp": 0.06, "cost": 45.0, "error": 2000.0},
      {"file": src, "series": "float64", "dp": 0.02, "cost": 900.0, "error": None}]
  assert v["lines"] == [["float32", [20.0, 160.0], [2100.0, 1300.0]],   # by cost; no error,
                        ["float64", [45.0], [2000.0]]]                   # not drawn


def test_03_without_results_says_so(monkeypatch, tmp_path):
  params = TINY["03_speed_vs_accuracy.ipynb"].format(results=str(tmp_path / "none" / "*.json"))
  nb, out, v = run_notebook("03_speed_vs_accuracy.ipynb", params,
                            {"fig": "fig", "files": "files", "records": "records"}, monkeypatch)
  assert v == {"fig": None, "files": [], "records": []} and _images(nb) == 0
  assert "no benchmark results" in out.lower()
  assert "03_speed_vs_accuracy: no results" in out
