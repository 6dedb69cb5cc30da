"""The notebooks run top to bottom at a tiny size (their parameters cell replaced).

Each notebook's first code cell is tagged ``parameters``; the test swaps its source for a
tiny run (the same names, checked), executes the notebook with nbclient on the python3
kernel, and checks that no cell errored, that the notebook's last line was printed and
that its figures exist (a check cell appended after the last one).
"""
from __future__ import annotations

import ast
import json
import os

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
print("CHECK " + _json.dumps({{name: type(globals()[name]).__name__ if name in globals() else None
                              for name in {names!r}}}))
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


def run_notebook(name: str, params: str, check_names=(), monkeypatch=None):
  """Executes notebooks/NAME with its parameters cell replaced; returns (nb, stdout, check)."""
  nb = nbformat.read(os.path.join(NOTEBOOKS, name), as_version=4)
  cell = _parameters_cell(nb)
  assert _names(params) == _names(cell.source), "tiny parameters out of step with the notebook's"
  cell.source = params.strip()
  nb.cells.append(nbformat.v4.new_code_cell(CHECK.format(names=list(check_names))))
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
  nb, out, check = run_notebook(
      "01_dam_break.ipynb", TINY["01_dam_break.ipynb"],
      ["sol", "fig_profiles", "fig_pressure", "fig_levels", "m"], monkeypatch)
  assert check == {"sol": "Solution", "fig_profiles": "Figure", "fig_pressure": "Figure",
                   "fig_levels": "Figure", "m": "dict"}
  assert "01_dam_break: " in out and "5 instants to t = 0.05 s" in out and "3 profiles" in out
  assert _images(nb) >= 3


def test_02_calibration(monkeypatch):
  nb, out, check = run_notebook(
      "02_calibration.ipynb", TINY["02_calibration.ipynb"],
      ["problem", "best", "history", "landscape", "fig_landscape", "fig_fit", "fig_series"],
      monkeypatch)
  assert check["fig_landscape"] == check["fig_fit"] == check["fig_series"] == "Figure"
  assert check["best"] == "dict" and check["history"] == "list"
  assert "02_calibration: " in out
  summary = json.loads(next(l for l in out.splitlines()
                            if l.startswith("02_calibration: "))[len("02_calibration: "):])
  assert summary["iterations"] == 3                      # ITERS = 2: the start and two steps
  assert summary["landscape_method"].startswith("jax.vmap over 4 candidates")
  assert summary["candidates"] == 4                      # 3 candidates and the truth
  assert summary["loss_after"] <= summary["loss_before"]
  assert _images(nb) >= 3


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
  nb, out, check = run_notebook("03_speed_vs_accuracy.ipynb", params,
                                ["records", "fig"], monkeypatch)
  assert check == {"records": "list", "fig": "Figure"}
  assert "03_speed_vs_accuracy: 3 records drawn (4 read) from 1 file(s)" in out, out
  assert "broken.json" in out                            # an unreadable file is named, skipped
  assert _images(nb) >= 1


def test_03_without_results_says_so(monkeypatch, tmp_path):
  params = TINY["03_speed_vs_accuracy.ipynb"].format(results=str(tmp_path / "none" / "*.json"))
  nb, out, check = run_notebook("03_speed_vs_accuracy.ipynb", params, ["fig"], monkeypatch)
  assert check == {"fig": "NoneType"}
  assert "no benchmark results" in out.lower()
  assert "03_speed_vs_accuracy: no results" in out
