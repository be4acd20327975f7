"""The documentation: the site builds with warnings as errors (a broken API reference or link
fails here), and the tutorial runs from top to bottom."""

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_the_docs_site_builds_strictly(tmp_path):
    pytest.importorskip("mkdocstrings")
    run = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(tmp_path / "site")],
                         cwd=REPO, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    reference = (tmp_path / "site" / "reference" / "pipeline" / "index.html").read_text()
    for name in ("Recognizer", "fit_descriptors", "unknown_threshold", "FeatureParams"):
        assert name in reference
    assert "from_open3d" in (tmp_path / "site" / "reference" / "cloud-io" / "index.html").read_text()


def test_the_readme_links_to_pages_that_exist():
    import re

    text = (REPO / "README.md").read_text()
    links = re.findall(r"\]\((docs/[^)#]+)", text)
    assert links and all((REPO / link).exists() for link in links), [lk for lk in links if not (REPO / lk).exists()]


@pytest.mark.slow
def test_the_tutorial_runs_from_top_to_bottom():
    jupytext = pytest.importorskip("jupytext")
    nbclient = pytest.importorskip("nbclient")
    notebook = jupytext.read(REPO / "docs" / "tutorial.md")
    assert sum(c.cell_type == "code" for c in notebook.cells) >= 6
    client = nbclient.NotebookClient(notebook, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(REPO)}})
    client.execute()
    outputs = "".join(o.get("text", "") for c in notebook.cells for o in c.get("outputs", []))
    assert "leave-sequence-out accuracy" in outputs and "label: bowl" in outputs
