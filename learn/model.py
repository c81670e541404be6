"""One model assembled from a mode's parts (``ModelConfig.contacts/forces/initial/coupling``).

Parameter prefixes are fixed per part, so a stage's checkpoint loads strictly into the next stage:
``cp_tower.*`` (encoder + contact head), ``force_tower.*`` (encoder), ``decoder.*``, ``regressor.*``,
``init_head.*``. Only the parts a mode uses are built.

Outputs are SI (DESIGN §3): contacts = r_obj · head (object frame, m; ``soft`` puts them on the
surface). Forces (world frame, N) by ``ModelConfig.force_head``: ``wrench`` (the default) predicts each
frame's net wrench as a residual on the static hold's (F = −m·g, τ = 0; units m·|g| and m·|g|·r_obj) and
splits it over the contacts with :func:`learn.split.split_wrench` — minimum norm, pushing, inside the
cones, as the static-hold baseline and the fit split it — so at initialisation the model *is* the static
hold; ``paper`` = m·|g| · head per finger (the paper's); ``cone`` keeps those pushing inside the cones.
The closed-loop decoder is fed the *simulated* state of the previous step (LEARN.md §1.0), through the
:class:`learn.simulate.SimLayer`; gradients flow back through the simulator into the state input.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from forceopt.errors import ForceoptError
from forceopt.geometry.camera import Camera
from forceopt.geometry.rotations import unitquat_to_rotmat
from learn.config import ModelConfig
from learn.data import ClipBatch, ObjectTable
from learn.losses import project_keypoints
from learn.parts import (
    ContactHead,
    DecoderCell,
    ForceRegressor,
    InitialStateHead,
    SequenceEncoder,
    cone_forces,
    embed_frames,
    motion_channels,
    motion_scale,
    soft_surface,
    zero_last,
)
from learn.simulate import SimLayer, sanitize_state
from learn.split import split_wrench

IMAGE_WH = (1920.0, 1080.0)


@dataclass(frozen=True, eq=False)
class Prediction:
    """What the model predicts for a batch (B clips, T frames, K = 5).

    Attributes:
        contacts: (B, K, 3) m object frame predicted by the tower, or None (contacts = gt).
        contacts_used: (B, K, 3) what the simulator applied the forces at.
        forces: (B, T-1, K, 3) N world, or None (cp-only).
        states: (B, T, 13) simulated states (row 0 = the initial state), or None.
        ok: (B,) bool, False where the simulation went non-finite (dropped from the loss).
        state0: (B, 13) the initial state used.
        wrenches: (B, T-1, 6) [F N; τ N·m about the COM] world: the net wrench the ``wrench`` head asked
            for (its split reproduces it where the cones allow), or None for the per-finger heads.
    """

    contacts: torch.Tensor | None
    contacts_used: torch.Tensor
    forces: torch.Tensor | None
    states: torch.Tensor | None
    ok: torch.Tensor
    state0: torch.Tensor
    wrenches: torch.Tensor | None = None


IMAGE_SPATIAL = 49  # h·w of a 224² input's feature map


def _encoder(cfg: ModelConfig, c_in: int, spatial: int) -> SequenceEncoder:
    # a smaller map (the oracle's 1×1) gets more channels: every input's frame embedding is E·49 wide
    channels = cfg.embed_channels * max(1, IMAGE_SPATIAL // spatial)
    return SequenceEncoder(c_in, spatial, channels, cfg.init_embed, cfg.hidden, cfg.layers, cfg.mlp_hidden,
                           cfg.dropout)


class ForceModel(nn.Module):
    """The network of a mode.

    Args:
        cfg: widths and parts; feature_channels / feature_spatial: backbone C and h·w.
    forward(batch, features (B, T, C, h, w) float16 or float32, sim) -> Prediction.
    """

    def __init__(self, cfg: ModelConfig, feature_channels: int, feature_spatial: int, camera: Camera | None = None):
        super().__init__()
        self.cfg = cfg
        if cfg.decoder_keypoints and camera is None:
            raise ForceoptError("decoder_keypoints: the model needs the dataset's camera to project the keypoints")
        self.camera = camera  # a frozen value (the dataset's intrinsics), not learned state
        c_backbone = feature_channels
        if cfg.motion != "none":  # the force tower reads [features, Δ, Δ²] or [Δ, Δ²] (parts.motion_channels)
            feature_channels = (3 if cfg.motion == "add" else 2) * c_backbone
        if cfg.contacts == "tower" and cfg.contact_residual:
            self.cp_tower = nn.ModuleDict({"encoder": _encoder(cfg, c_backbone, feature_spatial),
                                           "head": ContactHead(cfg.hidden, cfg.mlp_hidden, cfg.dropout)})
            if cfg.contact_prior != "none":
                zero_last(self.cp_tower["head"].net)
        if cfg.contacts == "tower" and cfg.contact_prior != "none":
            # (O, K, 3) m object frame: the train split's mean contacts per object (set_contact_prior)
            self.register_buffer("contact_mean", torch.zeros(0, 5, 3, dtype=torch.float64))
        if cfg.forces != "none":
            self.force_tower = nn.ModuleDict({"encoder": _encoder(cfg, feature_channels, feature_spatial)})
        head = {"n_out": 6, "residual": True} if cfg.force_head == "wrench" else {}
        if cfg.forces == "decoder":
            self.decoder = DecoderCell(cfg.hidden, cfg.state_embed, cfg.mlp_hidden, cfg.dropout, **head,
                                       n_extra=20 if cfg.decoder_keypoints else 0,
                                       contacts_in=cfg.decoder_contacts)
        elif cfg.forces == "regressor":
            self.regressor = ForceRegressor(cfg.hidden, cfg.state_embed, cfg.mlp_hidden, cfg.dropout, **head)
        if cfg.initial == "predicted":
            self.init_head = InitialStateHead(cfg.mlp_hidden, cfg.dropout)
        side = int(round(feature_spatial ** 0.5))
        self.register_buffer("feature_mean", torch.zeros(c_backbone, side, side))
        self.register_buffer("feature_std", torch.ones(c_backbone, 1, 1))
        if cfg.motion != "none":
            self.register_buffer("motion_scale", torch.ones(2 * c_backbone, 1, 1))

    def set_contact_prior(self, mean_contacts: torch.Tensor) -> None:
        """(O, K, 3) m object frame: the train split's mean contacts of each object of the table."""
        self.contact_mean = mean_contacts.double().clone()

    def set_feature_stats(self, table: torch.Tensor) -> None:
        """Standardisation of the features (``ModelConfig.feature_norm``) from the train split's cached
        features ``table`` (N, C, h, w): per-element mean, per-channel sd of the rest."""
        t = table.float()
        self.feature_mean.copy_(t.mean(0))
        self.feature_std.copy_((t - self.feature_mean).std(dim=(0, 2, 3)).clamp_min(1e-4)[:, None, None])
        if self.cfg.motion != "none":  # its rows run in time order within each recording (the frame table's)
            self.motion_scale.copy_(motion_scale(t, 1e-2 * self.feature_std, self.cfg.motion_window))

    # ------------------------------------------------------------------ pieces
    def initial_state(self, batch: ClipBatch, objects: ObjectTable) -> torch.Tensor:
        if self.cfg.initial == "given":
            return batch.state0
        kp = batch.keypoints_px[:, :3] / torch.tensor(IMAGE_WH, dtype=batch.keypoints_px.dtype)
        r = objects.radius[batch.object_index]
        kp_r = objects.keypoints[batch.object_index] / r[:, None, None]
        return self.init_head(kp, batch.visible[:, :3], kp_r).double()

    def encode(self, features, pose0, context=None, reach=None) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
        """Every tower's encoder on the features (standardised inside the frame embedding): [(out (B, T, H),
        h (B, H), c (B, H))] for the CP tower (if any), then the force tower (if any). Both towers' 1×1 convs
        run as one when they read the same input (without ``motion``: with it, the CP tower reads the
        features, the force tower their motion channels); their LSTMs run one after the other. ``context``,
        ``reach``: the clip's
        features with its recording's frames either side, for the motion channels
        (:func:`learn.parts.motion_channels`)."""
        cp = getattr(self, "cp_tower", None)
        force = getattr(self, "force_tower", None)
        encs = [t["encoder"] for t in (cp, force) if t is not None]
        if self.cfg.motion == "none":
            frames = embed_frames([e.frame for e in encs], features, *self._input_norm())
        else:
            # where the fingers are is in the frames, not in their differences: the contact tower reads
            # the features themselves, the force tower the motion channels
            moving = motion_channels(features, self.motion_scale, keep=self.cfg.motion == "add",
                                     window=self.cfg.motion_window, context=context, reach=reach)
            frames = [] if cp is None else embed_frames([cp["encoder"].frame], features, *self._feature_norm())
            if force is not None:
                frames += embed_frames([force["encoder"].frame], moving, *self._input_norm())
        xs = [e.lstm_input(f, pose0) for e, f in zip(encs, frames)]
        return [e.recur(*x) for e, x in zip(encs, xs)]

    def _feature_norm(self) -> tuple:
        """The features' standardisation (mean (C, h, w), std (C, 1, 1)), or () without ``feature_norm``."""
        return (self.feature_mean, self.feature_std) if self.cfg.feature_norm else ()

    def _input_norm(self) -> tuple:
        """The force tower's input standardisation (mean (C', h, w), std (C', 1, 1)) for :func:`embed_frames`,
        or () for none: the features' (``feature_norm``); the motion channels come standardised
        (:func:`learn.parts.motion_channels`), so ``only`` needs none and ``add`` pads with mean 0, sd 1."""
        if self.cfg.motion == "none":
            return self._feature_norm()
        if not self.cfg.feature_norm or self.cfg.motion == "only":
            return ()
        n = self.motion_scale.shape[0]
        return (torch.cat([self.feature_mean, self.feature_mean.new_zeros(n, *self.feature_mean.shape[1:])]),
                torch.cat([self.feature_std, torch.ones_like(self.motion_scale)]))

    def predict_contacts(self, last, batch: ClipBatch, objects: ObjectTable):
        """(B, K, 3) m object frame from the CP tower's last output ``last`` (B, H), or the prior alone
        when there is no tower (``last`` None; and the normals there, or None)."""
        r = objects.radius[batch.object_index][:, None, None]
        raw = 0.0 if last is None else self.cp_tower["head"](last).double()
        if self.cfg.contact_prior != "none":
            if len(self.contact_mean) != len(objects.names):
                raise ForceoptError(f"contact_prior {self.cfg.contact_prior}: the model has no mean contacts "
                                    "for this object table (set_contact_prior from the train split)")
            prior = self.contact_mean[batch.object_index]
            if self.cfg.contact_prior == "fingertips":
                if batch.fingertip_contacts is None:
                    raise ForceoptError("contact_prior fingertips: the batch has no fingertip contacts "
                                        "(ClipDataset.fit_fingertip_contacts)")
                prior = torch.where(torch.isfinite(batch.fingertip_contacts), batch.fingertip_contacts, prior)
            raw = prior / r + raw
        if self.cfg.surface == "soft":
            pts, nrm = soft_surface(raw, objects.surface_points[batch.object_index] / r,
                                    objects.surface_normals[batch.object_index], self.cfg.surface_temperature)
            return pts * r, nrm
        return raw * r, None

    def _normals_at(self, contacts, batch, objects):
        r = objects.radius[batch.object_index][:, None, None]
        _, n = soft_surface(contacts / r, objects.surface_points[batch.object_index] / r,
                            objects.surface_normals[batch.object_index], self.cfg.surface_temperature)
        return n

    def _keypoints_in_image(self, state, batch, objects):
        """(B, 2N) the object's keypoints at ``state`` (B, 13) projected, x / 1920, y / 1080; None unless
        ``decoder_keypoints``."""
        if not self.cfg.decoder_keypoints:
            return None
        px = project_keypoints(state[:, None], objects.keypoints[batch.object_index], self.camera)[:, 0]
        return (px / torch.tensor(IMAGE_WH, dtype=px.dtype)).flatten(1)

    def _forces(self, raw, state, contacts, normals_obj, batch, sim, warm=None):
        """The head's raw output at ``state`` (B, 13) -> (forces (B, K, 3) N world, wrench (B, 6) or None,
        the split's dual (B, 6) or None: the next frame's warm start ``warm``).

        raw: (B, 3K) per finger (``paper``, ``cone``) or (B, 6) the wrench residual (``wrench``);
        contacts, normals_obj (B, K, 3) object frame (m; unit inward)."""
        o = batch.object_index
        weight = sim.weight[o]
        raw = raw.double()
        if self.cfg.force_head == "paper":
            return raw.reshape(-1, 5, 3) * weight[:, None, None], None, None
        R = unitquat_to_rotmat(state[:, 3:7])
        n_world = normals_obj @ R.transpose(-1, -2)
        if self.cfg.force_head == "cone":
            return cone_forces(raw.reshape(-1, 5, 3), n_world, self.cfg.mu) * weight[:, None, None], None, None
        r = sim.objects.radius[o]
        torque = raw[:, 3:] * (weight * r)[:, None] if self.cfg.torque_residual else raw.new_zeros(len(raw), 3)
        force = raw[:, :3] * weight[:, None]
        if self.cfg.force_plane == "ray":  # the world frame is the camera's: the ray runs to the centre
            ray = torch.nn.functional.normalize(state[:, :3].detach().double(), dim=-1)
            force = force - (force * ray).sum(-1, keepdim=True) * ray
        elif self.cfg.force_plane == "image":
            force = torch.cat([force[:, :2], torch.zeros_like(force[:, 2:])], -1)
        wrench = static_hold_wrench(sim, o) + torch.cat([force, torque], -1)
        split = split_wrench(wrench, contacts @ R.transpose(-1, -2), n_world, self.cfg.mu, weight, r, warm,
                             self.cfg.cone_slack)
        return split.forces, wrench, split.dual

    # ------------------------------------------------------------------ forward
    def forward(self, batch: ClipBatch, features: torch.Tensor, sim: SimLayer) -> Prediction:
        objects = sim.objects
        state0, ok0 = sanitize_state(self.initial_state(batch, objects))
        pose0 = state0[:, :7]
        context = None
        if batch.context_reach is not None:  # features (B, T + 2C, ...): the clip in the middle
            context, pad = features, (features.shape[1] - batch.keypoints_px.shape[1]) // 2
            features = features[:, pad:features.shape[1] - pad]
        encoded = self.encode(features, pose0, context, batch.context_reach)
        contacts_pred, normals = None, None
        if self.cfg.contacts == "tower":
            last = encoded[0][0][:, -1] if hasattr(self, "cp_tower") else None
            contacts_pred, normals = self.predict_contacts(last, batch, objects)
        use_gt = self.cfg.contacts == "gt" or (self.cfg.coupling == "detached" and self.training)
        contacts = batch.contacts if use_gt else contacts_pred
        if use_gt and self.cfg.contacts == "tower":
            normals = None
        if self.cfg.forces == "none":
            return Prediction(contacts_pred, contacts, None, None, ok0, state0)
        if self.cfg.force_head != "paper" and normals is None:
            # the true contacts' own mesh normals (the static-hold baseline's); a prediction's, smoothed
            normals = batch.contact_normals if contacts is batch.contacts else \
                self._normals_at(contacts.detach(), batch, objects)
        r = objects.radius[batch.object_index][:, None, None]
        enc, h, c = encoded[-1]
        hc = (h, c)
        T = features.shape[1]
        wrenches = []
        if self.cfg.forces == "regressor":
            raw = self.regressor(enc, contacts / r)
            forces, dual = [], None
            starts = batch.frame_start_states()  # the annotated poses the forces act at
            for t in range(T - 1):
                f, w, dual = self._forces(raw[:, t], starts[:, t], contacts, normals, batch, sim, dual)
                forces.append(f)
                wrenches.append(w)
            forces = torch.stack(forces, 1)
            with torch.no_grad():  # the authors simulate the regressed forces only to measure them
                states, ok = sim.rollout(batch.object_index, state0.detach(), forces.detach(), contacts.detach())
            return Prediction(contacts_pred, contacts, forces, states, ok & ok0, state0, _stack(wrenches))
        state, states, forces = state0, [state0], []
        ok, dual = ok0, None
        step = self.decoder.unroll(enc)
        for t in range(T - 1):
            raw, hc = step(t, state, contacts / r, hc, self._keypoints_in_image(state, batch, objects))
            f, w, dual = self._forces(raw, state, contacts, normals, batch, sim, dual)
            state, ok_t = sim.step(batch.object_index, state, f, contacts)
            ok = ok & ok_t
            forces.append(f)
            wrenches.append(w)
            states.append(state)
        return Prediction(contacts_pred, contacts, torch.stack(forces, 1), torch.stack(states, 1), ok, state0,
                          _stack(wrenches))


def _stack(wrenches: list) -> torch.Tensor | None:
    return None if not wrenches or wrenches[0] is None else torch.stack(wrenches, 1)


def static_hold_wrench(sim: SimLayer, object_index: torch.Tensor) -> torch.Tensor:
    """(B, 6) the wrench that holds each object still, as simulated: F = −m·g (N, world), τ = 0."""
    f = -sim.bodies.mass[object_index][:, None] * sim.bodies.gravity[object_index]
    return torch.cat([f, torch.zeros_like(f)], -1).double()
