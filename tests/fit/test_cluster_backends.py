"""The ray and dask batch backends against real local clusters: a Ray head and a Dask scheduler (with
its workers) started as separate processes on 127.0.0.1, each running a 2-clip batch through
``run_batch(..., backend=..., address=...)``. Needs the ``cluster`` extra; skipped without it."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from forceopt.data.datasetforce import DatasetForce, read_pseudo_labels
from forceopt.fit.batch import run_batch
from tests.annotate.synthetic import write_box_dataset
from tests.fit.batch_stubs import StubFitConfig, stub_fit, stub_forces, stub_write

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow  # ~30-60 s: cluster processes start


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(argv: list[str], tmp_path: Path, name: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": f"{REPO}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
           "RAY_USAGE_STATS_ENABLED": "0"}
    log = open(tmp_path / f"{name}.log", "w")  # noqa: SIM115 (kept open for the process's life)
    # own session: stopped below by its process-group id (only the processes this test started)
    return subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)


def _wait_port(port: int, procs, logs: list[Path], timeout_s: float = 120.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if any(p.poll() is not None for p in procs):
            tails = "\n".join(log.read_text()[-2000:] for log in logs)
            raise RuntimeError(f"a cluster process exited early:\n{tails}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.5)
    raise TimeoutError(f"port {port} did not open")


def _two_clip_batch(tmp_path: Path, backend: str, address: str):
    root, out = tmp_path / "data", tmp_path / f"out_{backend}"
    if not root.exists():
        write_box_dataset(root, seed=4)
    ds = DatasetForce(root)
    calls = tmp_path / f"calls_{backend}.log"
    s = run_batch(root, "train", StubFitConfig(calls_log=str(calls)), out, jobs=2, backend=backend,
                  address=address, progress=False, fit_fn=stub_fit, write_fn=stub_write, limit=2)
    ids = ds.sequence_ids("train")[:2]
    assert s.n_items == 2 and s.n_computed == 2 and s.ok
    labels = read_pseudo_labels(s.merged_path)
    expected = {ds.load(i).timestamps: stub_forces(ds.load(i), 1.0) for i in ids}
    assert labels.keys() == expected.keys()
    for key, forces in expected.items():
        assert np.array_equal(labels[key], forces)
    pids = {int(line.split()[-1]) for line in calls.read_text().splitlines()}
    assert os.getpid() not in pids  # the items ran in the cluster's workers, not in this process
    return s


def test_ray_backend_on_a_local_head(tmp_path, monkeypatch):
    pytest.importorskip("ray")
    import secrets

    # Ray's default token authentication, with a token for this cluster only (the head inherits it,
    # the driver in this process reads it), so nothing is written to ~/.ray
    monkeypatch.setenv("RAY_AUTH_TOKEN", secrets.token_hex(32))
    port = _free_port()
    ray_bin = str(Path(sys.executable).parent / "ray")
    # a short temp dir: Ray's session sockets must fit AF_UNIX's 107-byte path limit
    temp = tempfile.mkdtemp(prefix="fo-ray-", dir="/tmp")
    head = _start([ray_bin, "start", "--head", "--block", "--node-ip-address", "127.0.0.1", "--port", str(port),
                   "--num-cpus", "2", "--include-dashboard", "false", "--disable-usage-stats",
                   "--temp-dir", temp], tmp_path, "ray")
    try:
        _wait_port(port, [head], [tmp_path / "ray.log"])
        _two_clip_batch(tmp_path, "ray", f"127.0.0.1:{port}")
    finally:
        _stop([head])
        shutil.rmtree(temp, ignore_errors=True)


def test_dask_backend_on_a_local_scheduler(tmp_path):
    pytest.importorskip("distributed")
    port = _free_port()
    dask_bin = str(Path(sys.executable).parent / "dask")
    addr = f"tcp://127.0.0.1:{port}"
    sched = _start([dask_bin, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                   tmp_path, "scheduler")
    procs = [sched]
    try:
        _wait_port(port, procs, [tmp_path / "scheduler.log"])
        procs.append(_start([dask_bin, "worker", addr, "--nthreads", "1", "--nworkers", "2", "--no-dashboard",
                             "--local-directory", str(tmp_path / "dask")], tmp_path, "worker"))
        from distributed import Client

        with Client(addr) as c:
            c.wait_for_workers(2, timeout=120)
        _two_clip_batch(tmp_path, "dask", addr)
    finally:
        _stop(procs[::-1])
