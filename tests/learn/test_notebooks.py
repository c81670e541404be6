"""Every notebook executes (jupytext → nbclient) on the tiny preset, so none can rot. The notebooks run
the tiny experiments they read when their JSON is absent; the session fixture runs them once for all."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = ("generalization", "few_shot", "robustness")


@pytest.fixture(scope="module")
def tiny_results(tmp_path_factory):
    from learn.experiments import PRESETS, run_preset

    base = tmp_path_factory.mktemp("nb")
    run_preset(PRESETS["tiny"], ("tab3", "fig7", "fig8"), out=base / "runs", results=base / "results", progress=False)
    return base


@pytest.mark.slow
@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_executes(name, tiny_results, monkeypatch):
    import jupytext
    from nbclient import NotebookClient

    monkeypatch.setenv("LEARN_PRESET", "tiny")
    monkeypatch.setenv("LEARN_RESULTS", str(tiny_results / "results"))
    monkeypatch.setenv("LEARN_RUNS", str(tiny_results / "runs"))
    monkeypatch.setenv("PYTHONPATH", str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = jupytext.read(ROOT / "notebooks" / f"{name}.py")
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(ROOT)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    assert "preset: tiny" in text
    assert any("image/png" in o.get("data", {}) for o in outputs)  # the plot was drawn
