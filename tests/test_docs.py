import os

from sph2p_jax import config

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
