"""The package's folders are its layers (docs/architecture.md): each imports only from the
folders before it in LAYERS, with the two exceptions the architecture page names."""
from __future__ import annotations

import ast
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = os.path.join(ROOT, "sph2p_jax")
LAYERS = ("physics", "numerics", "io", "measure", "")   # "": sph2p_jax/*.py, the top
EXCEPTIONS = {("sph2p_jax/physics/params.py", "sph2p_jax.io"),        # the schema's defaults
              ("sph2p_jax/physics/continuity.py", "sph2p_jax.numerics"),  # reduce_pairs
              ("sph2p_jax/physics/walls.py", "sph2p_jax.numerics")}


def _layer(module: str) -> str | None:
  parts = module.split(".")
  if parts[0] != "sph2p_jax" or module == "sph2p_jax.__version__":
    return None                                  # outside the package, or its face
  return parts[1] if len(parts) > 1 and parts[1] in LAYERS[:-1] else ""


def _imports(source: str):
  for node in ast.walk(ast.parse(source)):
    if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
      if node.module == "sph2p_jax":
        yield from (f"sph2p_jax.{a.name}" for a in node.names)
      else:
        yield node.module
    elif isinstance(node, ast.Import):
      yield from (a.name for a in node.names)


def upward_imports(root: str = PKG) -> set:
  """(file, imported module) for every import of a later layer than the file's."""
  found = set()
  for folder, _, files in os.walk(root):
    for name in files:
      if not name.endswith(".py"):
        continue
      path = os.path.join(folder, name)
      rel = os.path.relpath(path, os.path.dirname(root)).replace(os.sep, "/")
      mine = _layer(rel[:-3].replace("/", "."))
      with open(path) as f:
        for module in _imports(f.read()):
          other = _layer(module)
          if other is not None and LAYERS.index(other) > LAYERS.index(mine):
            found.add((rel, module))
  return found


def test_every_module_lives_in_a_layer_folder():
  folders = sorted(d for d in os.listdir(PKG)
                   if os.path.isdir(os.path.join(PKG, d)) and not d.startswith("__"))
  assert folders == sorted(LAYERS[:-1])
  top = sorted(f for f in os.listdir(PKG) if f.endswith(".py"))
  assert top == ["__init__.py", "__main__.py", "api.py", "calibrate.py", "cli.py",
                 "plots.py", "run.py"]


def test_no_folder_imports_a_later_one():
  assert upward_imports() == EXCEPTIONS


def test_an_upward_import_is_found(tmp_path):
  pkg = tmp_path / "sph2p_jax"
  (pkg / "physics").mkdir(parents=True)
  (pkg / "physics" / "eos.py").write_text("from sph2p_jax.measure import probes\n"
                                          "from sph2p_jax import run, __version__\n"
                                          "from sph2p_jax.physics import kernel\n")
  assert upward_imports(str(pkg)) == {("sph2p_jax/physics/eos.py", "sph2p_jax.measure"),
                                      ("sph2p_jax/physics/eos.py", "sph2p_jax.run")}
