"""``learn`` simulates in the force frame its dataset records: body for the generator's data (its
default), world for a dataset that says so and for one that records no frame (the authors' release)."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from forceopt.data.default import default_data_root
from forceopt.sim import make_simulator
from learn import training as T
from learn.config import preset
from learn.data import ClipDataset
from learn.simulate import SimLayer


def _copy_with_sim(tmp_path, edit) -> Path:
    """The demo dataset with its recorded simulation settings edited by ``edit(sim dict) -> dict | None``."""
    root = tmp_path / "ds"
    shutil.copytree(default_data_root(), root)
    path = root / "synthetic" / "config.json"
    cfg = json.loads(path.read_text())
    cfg["sim"] = edit(cfg["sim"])
    path.write_text(json.dumps(cfg))
    return root


def _world(sim):
    return {**sim, "force_frame": "world"}


def _unrecorded(sim):  # written before the frame was recorded: no force_frame key
    return {k: v for k, v in sim.items() if k != "force_frame"}


def _no_sim(sim):  # like the authors' release: nothing about the simulation
    return None


def _spinning_step(layer: SimLayer, ds: ClipDataset) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """One frame of a fast-spinning clip start under a squeeze: the layer's next state (13,), and
    PyBullet's in each force frame by name."""
    item = ds[0]
    state = item["state0"].double().clone()[None]
    state[0, 10:13] = torch.tensor([6.0, -4.0, 3.0])  # rad/s: the frame's rotation separates the two frames
    contacts = item["contacts"].double()[None]
    forces = torch.zeros(1, contacts.shape[1], 3, dtype=torch.float64)
    forces[0, 0], forces[0, 1] = torch.tensor([2.0, 0.5, 0.0]), torch.tensor([-2.0, -0.5, 0.0])
    index = torch.tensor([int(item["object_index"])])
    with torch.no_grad():
        nxt, ok = layer.step(index, state, forces, contacts)
    assert bool(ok.all())
    obj = ds.objects.objects[int(item["object_index"])]
    ref = {frame: make_simulator("pybullet").rollout_object(
        obj, state[0].numpy(), forces.numpy(), contacts[0].numpy(),
        dataclasses.replace(layer.sim_config, force_frame=frame))[1] for frame in ("body", "world")}
    return nxt[0].numpy(), ref


@pytest.mark.parametrize("edit, frame", [(None, "body"), (_world, "world"), (_unrecorded, "world"),
                                         (_no_sim, "world")])
def test_the_simulator_layer_integrates_the_dataset_force_frame(tmp_path, edit, frame):
    root = default_data_root() if edit is None else _copy_with_sim(tmp_path, edit)
    ds = ClipDataset(root, "train", preset("tiny").data, load_frames=False)
    assert ds.reader.load(ds.reader.sequence_ids("train")[0]).force_frame == frame  # what the fit follows
    layer = SimLayer.for_dataset(preset("tiny").sim, ds)
    assert layer.sim_config.force_frame == layer.bodies.force_frame == frame
    got, ref = _spinning_step(layer, ds)
    other = "world" if frame == "body" else "body"
    np.testing.assert_allclose(got, ref[frame], rtol=0, atol=1e-9)  # PyBullet in the dataset's frame ...
    assert np.abs(ref[frame] - ref[other]).max() > 1e-3  # ... which the other frame is far from (~2)


def test_training_and_evaluation_build_their_simulator_from_the_dataset(tmp_path):
    """``build`` (what training and ``load_for_evaluation`` call) on a world-frame copy of the
    demo data simulates in the world frame, on the demo data itself in the body frame."""
    cfg = preset("tiny", "gt-cp")
    cfg = cfg.replace(train=dataclasses.replace(cfg.train, epochs=1, eval_every=1))
    world = _copy_with_sim(tmp_path, _world)
    assert T.build(cfg, world, progress=False).sim.bodies.force_frame == "world"
    assert T.build(cfg, None, progress=False).sim.bodies.force_frame == "body"
