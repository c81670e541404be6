"""The embedded default dataset: built once, atomically, safe under concurrent first use."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from forceopt.data import default
from forceopt.data.default import COMPLETE_MARKER, ensure_dataset, resolve_data_root
from forceopt.errors import ForceoptError


def _fake_build(out: Path) -> None:
    (out / "annotations").mkdir(parents=True)
    (out / "annotations" / "x.json").write_text("{}")


def test_builds_once_and_leaves_no_temporaries(tmp_path):
    calls = []

    def build(out):
        calls.append(out)
        _fake_build(out)

    target = tmp_path / "cache" / "demo"
    assert ensure_dataset(target, build) == target
    assert ensure_dataset(target, build) == target
    assert len(calls) == 1 and not calls[0].exists()  # built beside the target, then renamed
    assert (target / COMPLETE_MARKER).is_file() and (target / "annotations" / "x.json").is_file()
    assert sorted(p.name for p in target.parent.iterdir()) == [".demo.lock", "demo"]


def test_failed_build_leaves_nothing(tmp_path):
    target = tmp_path / "demo"

    def build(out):
        _fake_build(out)
        raise RuntimeError("generator crashed")

    with pytest.raises(RuntimeError):
        ensure_dataset(target, build)
    assert not target.exists()
    assert [p.name for p in tmp_path.iterdir()] == [".demo.lock"]
    with pytest.raises(ForceoptError, match="wrote no annotations"):
        ensure_dataset(target, lambda out: out.mkdir())
    # An interrupted older layout without the marker is replaced.
    (target / "junk").mkdir(parents=True)
    ensure_dataset(target, _fake_build)
    assert not (target / "junk").exists() and (target / COMPLETE_MARKER).is_file()


def test_concurrent_first_use_builds_once(tmp_path):
    target, log = tmp_path / "demo", tmp_path / "builds.log"
    script = textwrap.dedent(f"""
        import time
        from pathlib import Path
        from forceopt.data.default import ensure_dataset
        def build(out):
            with open({str(log)!r}, "a") as f:
                f.write("build\\n")
            time.sleep(1.0)  # long enough that the other process reaches the lock meanwhile
            (out / "annotations").mkdir(parents=True)
            (out / "annotations" / "a.json").write_text("{{}}")
        print(ensure_dataset(Path({str(target)!r}), build))
    """)
    procs = [subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=60)[0].strip() for p in procs]
    assert [p.returncode for p in procs] == [0, 0]
    assert outs == [str(target), str(target)]
    assert log.read_text() == "build\n"
    assert (target / "annotations" / "a.json").read_text() == "{}"


def test_default_root_uses_the_cache_env(tmp_path, monkeypatch):
    monkeypatch.setenv("FORCEOPT_CACHE", str(tmp_path))
    ensure_dataset(tmp_path / default.DEMO_NAME, _fake_build)  # as if generated earlier
    assert default.default_data_root() == tmp_path / default.DEMO_NAME
    assert resolve_data_root(None) == tmp_path / default.DEMO_NAME


def test_missing_generator_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("FORCEOPT_CACHE", str(tmp_path))
    monkeypatch.setitem(sys.modules, "forceopt.data.synth", None)  # import now raises ImportError
    with pytest.raises(ForceoptError, match="no default dataset: the synthetic generator is not available"):
        default.default_data_root()
    assert not (tmp_path / default.DEMO_NAME).exists()


def test_resolve_explicit_data_root(tmp_path):
    with pytest.raises(ForceoptError, match="--data: .*nope does not exist"):
        resolve_data_root(tmp_path / "nope")
    with pytest.raises(ForceoptError, match="is not a DatasetForce dataset"):
        resolve_data_root(tmp_path)
    (tmp_path / "annotations").mkdir()
    assert resolve_data_root(tmp_path) == tmp_path
