"""A run directory as ParaView sees it; run with ParaView's Python, not the project's:

  pvpython scripts/paraview_run.py check DIR [DIR ...]
      one JSON line per DIR: what ParaView's Xdmf3 reader reads from DIR/results.xdmf
      at each of its time steps (time, points, cells, point arrays, density and
      pressure ranges, bounds)
  xvfb-run -a -s "-screen 0 1920x1080x24" pvbatch scripts/paraview_run.py render DIR PNG [TIME] [pressure]
      the particles at TIME (default: the last snapshot) coloured by phase, walls grey,
      or with "pressure" by their pressure, walls included (their wall model's)
      (pvbatch of Debian's paraview renders through X: xvfb-run gives it a display, of
      24 bits: its default 8-bit screen aborts the OpenGL window);
      a 3-D run's far half (y >= mid-tank) seen from the near side, z up

tests/test_crash_output.py runs `check`; `render` drew docs/figures/paraview_zhou_phase.png.
"""
import json
import os
import sys
import tomllib

from paraview import simple

# 2 kind + phase: water (fluid, phase 0), air (fluid, phase 1), wall (boundary)
MATERIALS = (("water", (0.12, 0.38, 0.85)), ("air", (0.80, 0.90, 1.00)),
             ("wall", (0.35, 0.35, 0.35)))


def read(run_dir: str):
  return simple.Xdmf3ReaderS(FileName=[os.path.join(run_dir, "results.xdmf")])


def check(run_dir: str) -> dict:
  """Every time step of the run's index, updated and described."""
  reader = read(run_dir)
  steps = []
  for t in reader.TimestepValues:
    reader.UpdatePipeline(t)
    info = reader.GetDataInformation()
    steps.append({"time": t, "points": info.GetNumberOfPoints(),
                  "cells": info.GetNumberOfCells(),
                  "arrays": sorted(reader.PointData.keys()),
                  "density": list(reader.PointData["density"].GetRange()),
                  "pressure": list(reader.PointData["pressure"].GetRange()),
                  # DualSPHysics' names of the same data (output.DUALSPHYSICS_NAMES)
                  "aliases": {name: list(reader.PointData[name].GetRange())
                              for name in ("Rhop", "Press", "Idp")
                              if name in reader.PointData.keys()},
                  "bounds": list(info.GetBounds())})
  return {"dir": run_dir, "steps": steps}


def render(run_dir: str, png: str, time: float | None = None, field: str = "material") -> None:
  """The particles at ``time`` as discs of diameter 0.9 dp, coloured by material, or
  (field "pressure") by pressure, from 0 to the snapshot's largest."""
  with open(os.path.join(run_dir, "config.toml"), "rb") as f:
    scene = tomllib.load(f)["scene"]
  dp, dim = scene["dp"], scene.get("dim", 2)
  reader = read(run_dir)
  t = reader.TimestepValues[-1] if time is None else time
  material = simple.Calculator(Input=reader, ResultArrayName="material",
                               Function="2*kind+phase")
  material.UpdatePipeline(t)
  x0, x1, y0, y1, z0, z1 = material.GetDataInformation().GetBounds()
  if dim == 3:      # the far half of the tank, seen from the near side (-y): its walls
    mid = 0.5 * scene["tank"][1]                 # in front would hide the water
    material = simple.Clip(Input=material, ClipType="Plane")
    material.ClipType.Origin = [0.0, mid, 0.0]
    material.ClipType.Normal = [0.0, 1.0, 0.0]
    material.Invert = 0                          # keep y >= mid
    material.UpdatePipeline(t)
    y0, y1 = z0, z1                              # the view's vertical: z
  view = simple.CreateView("RenderView")
  view.ViewSize = [1600, 640]
  view.ViewTime = t
  view.OrientationAxesVisibility = 0
  view.UseColorPaletteForBackground = 0
  view.Background = [1.0, 1.0, 1.0]
  shown = simple.Show(material, view)
  shown.SetRepresentationType("Point Gaussian")
  shown.ShaderPreset = "Plain circle"
  shown.GaussianRadius = 0.45 * dp
  simple.ColorBy(shown, ("POINTS", field))
  lut = simple.GetColorTransferFunction(field)
  if field == "material":
    lut.InterpretValuesAsCategories = 1
    lut.Annotations = [str(v) for i, (name, _) in enumerate(MATERIALS) for v in (i, name)]
    lut.IndexedColors = [c for _, rgb in MATERIALS for c in rgb]
  else:
    lut.ApplyPreset("Viridis (matplotlib)", True)
    lut.RescaleTransferFunction(0.0, material.PointData[field].GetRange()[1])
    lut.AutomaticRescaleRangeMode = "Never"
  bar = simple.GetScalarBar(lut, view)
  bar.Title, bar.ComponentTitle = ("" if field == "material" else f"{field} [Pa]"), ""
  bar.TitleColor = [0.0, 0.0, 0.0]
  bar.LabelColor = [0.0, 0.0, 0.0]
  bar.Orientation = "Horizontal"
  bar.WindowLocation = "Upper Right Corner"
  bar.ScalarBarLength = 0.25
  shown.SetScalarBarVisibility(view, True)
  text = simple.Show(simple.Text(Text=f"t = {t:.2f} s"), view)
  text.Color = [0.0, 0.0, 0.0]
  text.FontSize = 24
  text.WindowLocation = "Upper Left Corner"
  # a 2-D view from +z (3-D: from -y, z up; scale: half the height seen), the tank 4 %
  # above the bottom edge, the time and the legend in a band above it
  aspect = view.ViewSize[0] / view.ViewSize[1]
  scale = 0.5 * max((y1 - y0 + dp) * 1.3, (x1 - x0 + dp) * 1.04 / aspect)
  cx, cy = 0.5 * (x0 + x1), y0 - 0.5 * dp + 0.92 * scale
  view.CameraParallelProjection = 1
  if dim == 3:
    view.CameraFocalPoint = [cx, mid, cy]
    view.CameraPosition = [cx, mid - 10.0, cy]
    view.CameraViewUp = [0.0, 0.0, 1.0]
  else:
    view.CameraFocalPoint = [cx, cy, 0.0]
    view.CameraPosition = [cx, cy, 10.0]
    view.CameraViewUp = [0.0, 1.0, 0.0]
  view.CameraParallelScale = scale
  simple.SaveScreenshot(png, view, ImageResolution=view.ViewSize)


def main(argv) -> int:
  if len(argv) >= 2 and argv[0] == "check":
    for run_dir in argv[1:]:
      print(json.dumps(check(run_dir)), flush=True)
    return 0
  field = "material"
  if len(argv) >= 4 and argv[0] == "render" and argv[-1] == "pressure":
    argv, field = argv[:-1], "pressure"
  if len(argv) in (3, 4) and argv[0] == "render":
    render(argv[1], argv[2], float(argv[3]) if len(argv) == 4 else None, field)
    return 0
  print(__doc__, file=sys.stderr)
  return 2


if __name__ == "__main__":
  # sys.exit(0) would make Debian's pvbatch tear down its GL context twice (GLXBadContext,
  # exit status 1): leave by the end of the script unless there is an error to report
  if main(sys.argv[1:]):
    sys.exit(2)
