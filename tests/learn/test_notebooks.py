"""Every notebook executes (jupytext → nbclient) on the tiny preset, so none can rot, and holds its
figures under CI's MPLBACKEND=Agg. The session fixture makes the tiny tables they read once for all; the
notebooks themselves only read (issue 24 §6): from any working directory they find the committed
results, and a missing experiment is an error, not a training run."""

from __future__ import annotations

import importlib.util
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


def _execute(name: str, cwd: Path):
    import jupytext
    from nbclient import NotebookClient

    nb = jupytext.read(ROOT / "notebooks" / f"{name}.py")
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(cwd)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    errors = [o for o in outputs if o.get("output_type") == "error"]
    assert not errors, errors[0].get("evalue")
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    return outputs, text


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_executes_and_holds_its_figures(name, tiny_results, monkeypatch):
    monkeypatch.setenv("LEARN_PRESET", "tiny")
    monkeypatch.setenv("MPLBACKEND", "Agg")  # as .ci/run sets it: the kernel inherits it
    base, runs = tiny_results
    monkeypatch.setenv("LEARN_RESULTS", str(base / "results"))
    monkeypatch.setenv("LEARN_RUNS", str(runs))
    monkeypatch.setenv("PYTHONPATH", str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    outputs, text = _execute(name, ROOT)
    assert "preset: tiny" in text
    figures = (ROOT / "notebooks" / f"{name}.py").read_text().count("plt.subplots(")
    pngs = sum("image/png" in o.get("data", {}) for o in outputs)
    assert figures >= 1 and pngs >= figures, f"{pngs} of {figures} figures rendered"
    # the tiny preset trains one seed: no interval, so no verdict drawn from one
    assert "better" not in text and "intervals separated" not in text
    if name != "generalization":
        assert "no interval" in text


def test_a_notebook_run_from_its_own_folder_reads_the_committed_results(monkeypatch):
    """Jupyter starts in notebooks/: the notebook reads results/learn/tiny/ and writes nothing there."""
    for var in ("LEARN_RESULTS", "LEARN_RUNS"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("LEARN_PRESET", "tiny")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("PYTHONPATH", str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    folder = ROOT / "notebooks"
    before = sorted(p.relative_to(folder) for p in folder.rglob("*") if "__pycache__" not in p.parts)
    _, text = _execute("few_shot", folder)
    assert "preset: tiny" in text and "command: python -m learn.experiments --preset tiny" in text
    after = sorted(p.relative_to(folder) for p in folder.rglob("*") if "__pycache__" not in p.parts)
    assert after == before


def test_a_missing_experiment_is_refused_not_trained(tmp_path, monkeypatch):
    monkeypatch.setenv("LEARN_RESULTS", str(tmp_path))
    spec = importlib.util.spec_from_file_location("nb_common", ROOT / "notebooks" / "_common.py")
    common = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(common)
    with pytest.raises(FileNotFoundError, match="do not train.*learn.experiments --preset"):
        common.load("fig7")
    assert list(tmp_path.iterdir()) == []
    one = {"metrics": {"kp_px": {"mean": 3.0, "ci95": None, "n": 1}}}
    two = {"metrics": {"kp_px": {"mean": 9.0, "ci95": 1.0, "n": 3}}}
    assert "no interval" in common.interval(one, "kp_px") and common.interval(two, "kp_px") == "9.00 ± 1.00"
    assert common.below(one, two, "kp_px", "better").startswith("no interval")
    assert common.below({"metrics": {"kp_px": {"mean": 1.0, "ci95": 1.0, "n": 3}}}, two, "kp_px", "better") == "better"
