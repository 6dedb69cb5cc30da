"""A calibration's forward evaluations on file: DIR/evaluations.csv, one row a run.

Each row holds the parameter values, the loss and the probe series at the output
instants, appended (and flushed) as soon as its batch is done; DIR/evaluations.json
holds what the rows are of: a fingerprint of the resolved scene, the probe, the data, the
window, the fitted parameters and the code (package version, git commit and the sha256 of
the package's files, so an uncommitted edit counts too: output.source_sha256), with the
column names. A calibration started again with the same ``--out`` (after a kill, or to
refine further) reads them back and does not run those points again; a calibration of
anything else is refused (``EvaluationsError``) before a row is written, so no run's
evaluations are mixed with another's or overwritten.
"""
from __future__ import annotations

import csv
import hashlib
import json
import os

import numpy as np

FILE, ABOUT = "evaluations.csv", "evaluations.json"


class EvaluationsError(ValueError):
  """DIR's evaluations are of another calibration; str() says what to do."""


def fingerprint(**about) -> str:
  """sha256 of ``about`` (JSON-able values: TOML text, lists of floats, names)."""
  text = json.dumps(about, sort_keys=True, default=lambda a: np.asarray(a).tolist())
  return hashlib.sha256(text.encode()).hexdigest()


class EvaluationFile:
  """DIR/evaluations.csv of one calibration (``key``: its fingerprint): ``known`` the
  rows read back (values [P], loss, series [T]); ``append`` adds a batch's."""

  def __init__(self, out_dir: str, key: str, params, times):
    self.path, about = os.path.join(out_dir, FILE), os.path.join(out_dir, ABOUT)
    self.params, self.times = tuple(params), np.asarray(times, float)
    self.columns = [*self.params, "loss", *(f"t={t:.9g}" for t in self.times)]
    self.known = []
    if os.path.exists(about):
      with open(about) as f:
        held = json.load(f)
      if held.get("fingerprint") != key or held.get("columns") != self.columns:
        raise EvaluationsError(
            f"{out_dir} holds the evaluations of another calibration (its scene, probe, "
            f"data, window, parameters or code differ): choose another --out, or remove "
            f"{self.path} and {about} to start again")
      self.known = self._read()
    else:
      os.makedirs(out_dir, exist_ok=True)
      with open(self.path, "w", newline="") as f:
        csv.writer(f).writerow(self.columns)
      with open(about, "w") as f:
        json.dump({"fingerprint": key, "columns": self.columns}, f, indent=1)
        f.write("\n")

  def _read(self):
    rows = []
    with open(self.path, newline="") as f:
      lines = f.read().split("\n")
    for line in lines[1:-1]:             # whole rows; after the last newline: "" or the
      cells = next(csv.reader([line]), [])   # row a kill cut short
      if len(cells) != len(self.columns):
        raise EvaluationsError(f"{self.path}: a row of {len(cells)} cells where the header "
                               f"has {len(self.columns)}: remove the file to start again")
      try:
        vals = np.array([float(c) for c in cells])
      except ValueError:
        raise EvaluationsError(f"{self.path}: a row that is not numbers ({line[:60]!r}...): "
                               "remove the file to start again") from None
      p = len(self.params)
      rows.append((vals[:p], float(vals[p]), vals[p + 1:]))
    if lines and lines[-1]:              # the kill's partial row: cut it off
      with open(self.path, "w", newline="") as f:
        f.write("\n".join(lines[:-1]) + "\n")
    return rows

  def find(self, values):
    """The (loss, series) held for ``values`` [P] (to 1e-12), or None."""
    for v, loss, series in self.known:
      if np.allclose(v, values, rtol=0, atol=1e-12):
        return loss, series
    return None

  def append(self, candidates, losses, series):
    with open(self.path, "a", newline="") as f:
      w = csv.writer(f)
      for v, loss, s in zip(np.atleast_2d(candidates), losses, series):
        w.writerow([repr(float(x)) for x in v] + [repr(float(loss))]
                   + [repr(float(x)) for x in s])
        self.known.append((np.asarray(v, float), float(loss), np.asarray(s, float)))
      f.flush()
      os.fsync(f.fileno())
