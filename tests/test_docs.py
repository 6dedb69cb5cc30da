import os

from sph2p_jax.io import config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_configuration_doc_lists_every_key_as_the_schema_does():
  text = open(os.path.join(ROOT, "docs", "configuration.md")).read()
  assert config.schema_markdown() in text, "regenerate docs/configuration.md from config.schema_markdown()"


def test_readme_links_the_docs():
  readme = open(os.path.join(ROOT, "README.md")).read()
  for doc in ("model.md", "configuration.md", "validation.md", "calibration.md",
              "performance.md", "stability.md", "api.md"):
    assert f"docs/{doc}" in readme, doc
    assert os.path.exists(os.path.join(ROOT, "docs", doc)), doc


def test_ci_runs_exactly_the_readme_test_command():
  """.ci/run is the README's test command (its ParaView line and its pytest line)."""
  readme = open(os.path.join(ROOT, "README.md")).read()
  ci = open(os.path.join(ROOT, ".ci", "run")).read().splitlines()
  lines = [l for l in readme.splitlines()
           if "-m pytest" in l or l.startswith("if command -v apt-get")]
  assert len(lines) == 2, lines
  for line in lines:
    assert line in ci, line
  assert "-n 2" in lines[1]                # both cores: the suite's budget (docs/performance.md)
