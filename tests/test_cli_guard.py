"""The entry-point guard every command shares (forceopt.cli.guard), and forceopt flags that said nothing
(issue 24 §3, §7): one line, a fixed exit status, nothing written."""

from __future__ import annotations

import errno

import pytest

from forceopt.cli.guard import run_guarded
from forceopt.cli.main import main
from forceopt.errors import ForceoptError


def _raise(exc):
    def body():
        raise exc
    return body


@pytest.mark.parametrize("exc, code, words", [
    (ForceoptError("x: bad"), 2, "prog: error: x: bad"),
    (OSError(errno.ENOSPC, "No space left on device", "/d/f"), 2,
     "prog: error: No space left on device: /d/f"),
    (OSError(errno.EROFS, "Read-only file system", "/ro/f"), 2, "prog: error: Read-only file system: /ro/f"),
    (FileNotFoundError(errno.ENOENT, "No such file", "/nope"), 2, "prog: error: file not found: /nope"),
    (KeyboardInterrupt(), 130, "prog: interrupted; go on with --resume"),
])
def test_guard_turns_user_errors_into_one_line(capsys, exc, code, words):
    assert run_guarded("prog", _raise(exc), interrupted="interrupted; go on with --resume") == code
    err = capsys.readouterr().err.splitlines()
    assert err == [words]


def test_guard_leaves_bugs_their_traceback():
    with pytest.raises(ZeroDivisionError):
        run_guarded("prog", _raise(ZeroDivisionError("bug")))


def _one_line(capsys):
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def test_fit_fps_0_is_refused_not_ignored(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["fit", "--sequence", "standin_048_hammer-c000-t0008", "--fps", "0", "--out", str(out)]) == 2
    assert "--fps: must be a positive frame rate, got 0" in _one_line(capsys)
    assert main(["data", "list", "--fps", "-5"]) == 2
    assert "--fps: must be a positive frame rate, got -5" in _one_line(capsys)
    assert not out.exists()


@pytest.mark.parametrize("backend, package", [("ray", "ray"), ("dask", "distributed")])
def test_a_missing_cluster_backend_is_refused_before_the_batch_folder_is_made(tmp_path, capsys, backend,
                                                                              package):
    import importlib.util

    if importlib.util.find_spec(package) is not None:
        pytest.skip(f"{package} is installed here")
    out = tmp_path / "b"
    assert main(["fit", "--split", "train", "--backend", backend, "--out", str(out)]) == 2
    assert f"--backend {backend}:" in _one_line(capsys)
    assert not out.exists()  # was: a .lock and an empty items/ folder
