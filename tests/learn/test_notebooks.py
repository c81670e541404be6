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
    # LEARN_TINY_RUNS: reuse a finished tiny sweep's runs (its records make run_preset skip training)
    runs = Path(os.environ.get("LEARN_TINY_RUNS", base / "runs"))
    run_preset(PRESETS["tiny"], ("tab3", "fig7", "fig8"), out=runs, results=base / "results", progress=False)
    return base, runs


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_executes(name, tiny_results, monkeypatch):
    import jupytext
    from nbclient import NotebookClient

    monkeypatch.setenv("LEARN_PRESET", "tiny")
    # the kernel inherits the environment: CI's MPLBACKEND=Agg would keep every figure out of the outputs
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    base, runs = tiny_results
    monkeypatch.setenv("LEARN_RESULTS", str(base / "results"))
    monkeypatch.setenv("LEARN_RUNS", str(runs))
    monkeypatch.setenv("PYTHONPATH", str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    nb = jupytext.read(ROOT / "notebooks" / f"{name}.py")
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(ROOT)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    assert "preset: tiny" in text
    assert any("image/png" in o.get("data", {}) for o in outputs)  # the plot was drawn
