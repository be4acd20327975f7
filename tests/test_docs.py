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


def test_the_readme_quick_start_runs_and_says_what_it_prints(tmp_path, monkeypatch, capsys):
    """The quick start's ``dbn3d predict`` and ``dbn3d scene`` lines, run as written (from the
    checkout, the shipped model): predict prints the label its comment names, scene writes its
    picture and JSON."""
    import re
    import shlex

    from dbn3d.cli import main

    block = (REPO / "README.md").read_text().split("## Quick start", 1)[1].split("```sh", 1)[1].split("```", 1)[0]
    lines = {line.split()[1]: line for line in block.splitlines() if line.startswith("dbn3d ")}
    predict, scene = lines["predict"], lines["scene"]
    monkeypatch.chdir(REPO)
    assert main(shlex.split(predict.split("#")[0])[1:]) == 0
    said = re.search(r"#\s*(\w+) ([0-9.]+)", predict)
    row = capsys.readouterr().out.splitlines()[-1].split()
    assert row[1:3] == [said.group(1), said.group(2)]
    args = shlex.split(scene.split("#")[0])[1:]
    args[args.index("-o") + 1] = str(tmp_path / "out")
    assert main(args) == 0
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["table_1_26.json", "table_1_26.png"]
