"""Atomic writes: one temp-name policy (host and pid in the name) and the clean-up of dead writers' files."""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import pytest

from forceopt.data import fileio
from forceopt.data.fileio import TMP_MARK, atomic_write_bytes, atomic_write_json, clean_stale_temps, temp_path


def _dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_temp_files_carry_host_and_pid_and_vanish(tmp_path):
    tmp = temp_path(tmp_path / "a.json")
    assert tmp.parent == tmp_path and tmp.name.startswith(f".a.json{TMP_MARK}{socket.gethostname()}-{os.getpid()}-")
    atomic_write_json(tmp_path / "a.json", {"b": 1, "a": [0.5]})
    assert (tmp_path / "a.json").read_text() == '{\n "a": [\n  0.5\n ],\n "b": 1\n}\n'  # canonical JSON
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]


def test_a_failed_write_leaves_the_old_file_and_no_temp(tmp_path, monkeypatch):
    atomic_write_bytes(tmp_path / "x.bin", b"old")

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(fileio.os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_bytes(tmp_path / "x.bin", b"new")
    monkeypatch.undo()
    assert (tmp_path / "x.bin").read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["x.bin"]


def test_clean_stale_temps_removes_dead_writers_files_only(tmp_path):
    host = socket.gethostname()
    dead = tmp_path / f".r.json{TMP_MARK}{host}-{_dead_pid()}-0123abcd"
    live = tmp_path / f".r.json{TMP_MARK}{host}-{os.getpid()}-0123abcd"
    other_host = tmp_path / f".r.json{TMP_MARK}{host}x-{_dead_pid()}-0123abcd"
    dashed = tmp_path / f".r.json{TMP_MARK}a-b-{_dead_pid()}-0123abcd"  # another host, with dashes
    unrelated = tmp_path / ".r.json.swap-new-abc"
    for p in (dead, live, other_host, dashed, unrelated):
        p.write_bytes(b"partial")
    (tmp_path / "sub").mkdir()
    below = tmp_path / "sub" / dead.name
    below.write_bytes(b"partial")
    assert clean_stale_temps(tmp_path) == 1
    assert not dead.exists()
    assert live.exists() and other_host.exists() and dashed.exists() and unrelated.exists() and below.exists()
    assert clean_stale_temps(tmp_path / "missing") == 0


def test_read_json_refuses_a_key_listed_twice(tmp_path):
    """json.load keeps the last of two equal keys silently: a time stamp listed twice would lose a frame."""
    from forceopt.errors import ForceoptError

    path = tmp_path / "a.json"
    path.write_text('{"obj": {"2020-01-01 10:00:00.000000": 1, "2020-01-01 10:00:00.000000": 2}}')
    with pytest.raises(ForceoptError, match=r"malformed JSON in .*a.json: key '2020-01-01 10:00:00.000000' "
                                            r"occurs twice in one object"):
        fileio.read_json(path)
    path.write_text('{"a": {"b": 1}, "c": [{"b": 2}, {"b": 3}]}')  # equal keys in different objects: fine
    assert fileio.read_json(path) == {"a": {"b": 1}, "c": [{"b": 2}, {"b": 3}]}
