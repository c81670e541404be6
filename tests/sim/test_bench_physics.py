"""Smoke test of ``forceopt bench physics`` at one repeat: one JSON object with the promised keys
(no timing assertions: speed is reported, not tested), and accuracy numbers that must hold."""

from __future__ import annotations

import json

from forceopt.cli.main import main

KEYS = ("pybullet_rollout_us", "fd_jacobian_ms", "raw_rollouts_ms", "replica_fwd_bwd_ms_per_clip_b1",
        "replica_fwd_bwd_ms_per_clip_b64", "fd_pybullet_ms_per_clip", "replica_speedup_vs_fd_per_clip",
        "max_abs_state_diff_vs_pybullet", "grad_max_rel_err_vs_fd", "machine", "fd_jacobians_ms_per_frame",
        "exact_vjp_ms_per_frame_b64", "mixed_batch_overhead", "casadi_frame_jacobian_us")


def test_bench_physics_json(capsys):
    assert main(["bench", "physics", "--json", "--repeats", "1"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    result = json.loads(out[0])
    for key in KEYS:
        assert key in result, key
    assert result["max_abs_state_diff_vs_pybullet"] <= 1e-9
    assert result["grad_max_rel_err_vs_fd"] <= 1e-4
    assert result["machine"]["torch_threads"] == 1


def test_bench_bad_flag_is_one_line(capsys):
    assert main(["bench", "physics", "--repeats", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["forceopt: error: --repeats: must be a positive finite number, got 0"]
