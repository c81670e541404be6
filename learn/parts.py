"""The network's parts (LEARN.md §1.0), each a small nn.Module with documented shapes.

Widths come from :class:`learn.config.ModelConfig`. Every MLP is the authors' ``[in, hidden, out]``:
Linear → LeakyReLU(0.01) → Dropout → Linear (2 Linear layers; the paper counts 3 widths).
"""

from __future__ import annotations

import functools

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from learn.lstm import lstm_layer
from learn.pointwise import pointwise_conv
from learn.split import contact_frames


def mlp(n_in: int, hidden: int, n_out: int, dropout: float) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, hidden), nn.LeakyReLU(0.01), nn.Dropout(dropout), nn.Linear(hidden, n_out))


class FrameEmbed(nn.Module):
    """1×1 conv of backbone features, flattened: (B, T, C, h, w) -> (B, T, E·h·w)."""

    def __init__(self, c_in: int, c_out: int, dropout: float):
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, 1)
        self.drop = nn.Dropout(dropout)

    def forward(self, feats):
        return embed_frames([self], feats)[0]


def embed_frames(embeds: list[FrameEmbed], feats, mean=None, std=None) -> list[torch.Tensor]:
    """Several towers' frame embeddings of the same features (B, T, C, h, w) (float16 from the cache, or
    float32) -> [(B, T, E·h·w)] float32, standardised first as (feats − mean) / std when given (mean
    (C, h, w), std (C, 1, 1)).

    ONE 1×1 convolution with the towers' kernels stacked (on the CPU :mod:`learn.pointwise`'s chunked
    GEMMs, measured faster there; torch's convolution on other devices), the standardisation folded
    into it: W·((x − m)/s) + b = (W/s)·x + (b − (W/s)·m), whose bias varies over the map (m does). The same numbers as standardising, then each tower's conv alone, to float rounding;
    then each tower's activation and dropout, in list order."""
    b, t, c = feats.shape[:3]
    w = torch.cat([e.conv.weight for e in embeds]).flatten(1)  # (E, C)
    bias = torch.cat([e.conv.bias for e in embeds])[:, None]
    if mean is not None:
        w = w / std.reshape(1, c)
        bias = bias - w @ mean.reshape(c, -1)
    x, bias = feats.reshape(b * t, c, -1), bias.expand(-1, feats.shape[3] * feats.shape[4])
    y = pointwise_conv(x, w, bias) if x.device.type == "cpu" else F.conv1d(x.to(w.dtype), w[:, :, None]) + bias
    y = y.split([e.conv.out_channels for e in embeds], 1)
    return [e.drop(F.leaky_relu(yi, 0.01)).reshape(b, t, -1) for e, yi in zip(embeds, y)]


MOTION_CLIP = 10.0  # soft clip of the standardised motion channels: a dropped keypoint or a cut is a jump


def motion_scale(table: torch.Tensor, floor: torch.Tensor, window: int = 0) -> torch.Tensor:
    """(2C, 1, 1) the robust scale (1.4826 · median absolute deviation, per channel) of the first and
    second differences (``window`` ≥ 3: the Savitzky–Golay derivatives, :func:`motion_channels`) of
    consecutive rows of a frame table (N, C, h, w) whose rows run in time order within each recording (the
    few differences across recordings are what the robust scale ignores), floored at ``floor`` (C, 1, 1)
    per channel (a channel that rarely changes, e.g. a visibility flag)."""
    t = table.float()
    if window:
        from scipy.signal import savgol_filter

        x = t.double().numpy()
        ds = [torch.from_numpy(savgol_filter(x, window, MOTION_POLYORDER, deriv=k, axis=0)).float()
              for k in (1, 2)]
    else:
        ds = [t[1:] - t[:-1], t[2:] - 2 * t[1:-1] + t[:-2]]
    scales = []
    for d in ds:
        d = d.transpose(0, 1).flatten(1)  # (C, ·)
        mad = (d - d.median(1, keepdim=True).values).abs().median(1).values
        scales.append(torch.maximum(1.4826 * mad, floor.flatten()))
    return torch.cat(scales)[:, None, None]


MOTION_POLYORDER = 2  # the local polynomial of the smoothed derivatives: constant acceleration per window


@functools.lru_cache(maxsize=64)
def savgol_operators(frames: int, window: int, pad: int = 0, before: int = 0,
                     after: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """(T, T + 2·pad) float64 linear maps from a clip's T frames, with ``pad`` frames of context either
    side, to its Savitzky–Golay first derivative at each frame and second derivative one frame earlier
    (per frame², a quadratic fitted over ``window`` frames; ``scipy.signal.savgol_coeffs``). Of the context,
    only the ``before`` frames just before the clip and the ``after`` just after exist (a recording's ends):
    the window is held inside them, and the other columns are zero."""
    from scipy.signal import savgol_coeffs

    lo, hi = pad - before, pad + frames + after  # the columns that exist: [lo, hi)
    n = hi - lo
    w = min(window, n if n % 2 else n - 1)
    order = min(MOTION_POLYORDER, w - 1)
    ops = []
    for deriv, lag in ((1, 0), (2, 1)):
        D = np.zeros((frames, frames + 2 * pad))
        for t in range(frames):
            at = max(pad + t - lag, lo)
            start = min(max(at - w // 2, lo), hi - w)
            D[t, start:start + w] = savgol_coeffs(w, order, deriv=deriv, pos=at - start, use="dot")
        ops.append(torch.from_numpy(D))
    return ops[0], ops[1]


@functools.lru_cache(maxsize=16)
def context_operators(frames: int, window: int, pad: int) -> tuple[torch.Tensor, torch.Tensor]:
    """((pad + 1)², T, T + 2·pad) float64: :func:`savgol_operators` for every (before, after) in
    [0, pad]², row ``before · (pad + 1) + after``."""
    ops = [savgol_operators(frames, window, pad, b, a) for b in range(pad + 1) for a in range(pad + 1)]
    return torch.stack([o[0] for o in ops]), torch.stack([o[1] for o in ops])


def motion_channels(feats: torch.Tensor, scale: torch.Tensor, keep: bool = True, window: int = 0,
                    context: torch.Tensor | None = None, reach: torch.Tensor | None = None) -> torch.Tensor:
    """Features (B, T, C, h, w) -> (B, T, 3C, h, w): the features (unless not ``keep``: (B, T, 2C, h, w)),
    their difference to the previous frame and their second difference (zero where a frame has no
    predecessor), the differences divided by ``scale`` (2C, 1, 1) (:func:`motion_scale`) and soft-clipped
    at ±MOTION_CLIP. Frame t's second difference x_t − 2x_{t−1} + x_{t−2} is the acceleration of frame
    t − 1, which the force of that frame causes: the decoder's step t − 1 reads the encoder's output at t.

    ``window`` ≥ 3 (odd): the derivatives of a quadratic fitted over ``window`` frames instead
    (:func:`savgol_operators`: the velocity at t, the acceleration at t − 1). A raw second difference of
    a slow motion is mostly the features' own jitter (silhouette moments quantised by the pixel grid);
    the fit averages it out.

    ``context`` (B, T + 2K, C, h, w): the clip's features with K frames of its recording either side, of
    which ``reach`` (B, 2) long [before, after] exist (:class:`learn.data.ClipDataset`'s
    ``motion_context``): the windows then reach past the clip's ends, where a clip alone can only fit
    them one-sided (needs ``window``)."""
    x = feats.float()
    if context is not None:
        pad = (context.shape[1] - x.shape[1]) // 2
        D1s, D2s = context_operators(x.shape[1], window, pad)
        which = reach[:, 0] * (pad + 1) + reach[:, 1]
        c = context.float()
        D1, D2 = D1s.to(c)[which], D2s.to(c)[which]
        d1, d2 = torch.einsum("bst,bt...->bs...", D1, c), torch.einsum("bst,bt...->bs...", D2, c)
    elif window:
        D1, D2 = (D.to(x.dtype) for D in savgol_operators(x.shape[1], window))
        d1, d2 = torch.einsum("st,bt...->bs...", D1, x), torch.einsum("st,bt...->bs...", D2, x)
    else:
        d1 = torch.zeros_like(x)
        d1[:, 1:] = x[:, 1:] - x[:, :-1]
        d2 = torch.zeros_like(x)
        d2[:, 2:] = d1[:, 2:] - d1[:, 1:-1]
    d = MOTION_CLIP * torch.tanh(torch.cat([d1, d2], 2) / scale / MOTION_CLIP)
    return torch.cat([x, d], 2) if keep else d


class SequenceEncoder(nn.Module):
    """Frame embedding ⊕ initial-pose embedding (repeated over T) -> LSTM.

    forward(feats (B, T, C, h, w), pose0 (B, 7) [p m, q xyzw]) -> (out (B, T, H), (h, c) of the last layer
    (B, H) each) — the "sequence embedding" that starts the decoder. The same in two halves,
    ``recur(*lstm_input(frame(feats), pose0))``, the second a pure function of its inputs that draws
    no random numbers.

    On the CPU the first layer reads the pose embedding once per clip, not once per frame
    (:mod:`learn.lstm`, measured faster there); the numbers are ``nn.LSTM``'s on the concatenated input,
    to float rounding. On other devices torch's fused LSTM runs on that input.
    """

    def __init__(self, c_in: int, spatial: int, embed: int, init_embed: int, hidden: int, layers: int,
                 mlp_hidden: int, dropout: float):
        super().__init__()
        self.frame = FrameEmbed(c_in, embed, dropout)
        self.init = mlp(7, mlp_hidden, init_embed, dropout)
        self.lstm = nn.LSTM(embed * spatial + init_embed, hidden, num_layers=layers, batch_first=True)

    def lstm_input(self, frame_embedding, pose0) -> tuple[torch.Tensor, ...]:
        """(B, T, F) frame embedding, (B, 7) pose -> (x (B, T, F), pose embedding (B, init_embed), the LSTM's
        weights in ``torch.lstm``'s order), the arguments of :meth:`recur`."""
        weights = [t for layer in self.lstm.all_weights for t in layer]
        return (frame_embedding, self.init(pose0.float()), *weights)

    def recur(self, x, e0, *weights):
        """The LSTM (zero initial state) on ``[x_t, e0]`` with ``weights``: x (B, T, F), e0 (B, I - F) ->
        out (B, T, H), last layer's final h (B, H) and c (B, H)."""
        lstm = self.lstm
        if x.device.type != "cpu":
            return _torch_lstm(lstm, x, e0, weights, self.training)
        out, c = lstm_layer(x, e0, *weights[:4])  # out time-major (T, B, H)
        if lstm.num_layers > 1:
            # nn.LSTM's dropout on every layer's output but the last; torch.lstm below applies it
            # between the later layers only
            out = nn.functional.dropout(out, lstm.dropout, self.training)
            h0 = x.new_zeros(lstm.num_layers - 1, x.shape[0], lstm.hidden_size)
            out, _, cn = torch.lstm(out, (h0, h0), list(weights[4:]), lstm.bias, lstm.num_layers - 1,
                                    lstm.dropout, self.training, lstm.bidirectional, False)
            c = cn[-1]
        return out.transpose(0, 1), out[-1], c

    def forward(self, feats, pose0):
        out, h, c = self.recur(*self.lstm_input(self.frame(feats), pose0))
        return out, (h, c)


def _torch_lstm(lstm: nn.LSTM, x, e0, weights, training: bool):
    """:meth:`SequenceEncoder.recur` as ``torch.lstm`` (``nn.LSTM``'s function) on ``[x_t, e0]``."""
    h0 = x.new_zeros(lstm.num_layers, x.shape[0], lstm.hidden_size)
    seq = torch.cat([x, e0[:, None].expand(-1, x.shape[1], -1)], -1)
    out, h, c = torch.lstm(seq, (h0, h0), list(weights), lstm.bias, lstm.num_layers, lstm.dropout, training,
                           lstm.bidirectional, True)
    return out, h[-1], c[-1]


class ContactHead(nn.Module):
    """Contact points from the CP tower's last output: (B, H) -> (B, K, 3) in units of the object radius."""

    def __init__(self, hidden: int, mlp_hidden: int, dropout: float, k: int = 5):
        super().__init__()
        self.k = k
        self.net = mlp(hidden, mlp_hidden, 3 * k, dropout)

    def forward(self, h):
        return self.net(h).reshape(-1, self.k, 3)


def zero_last(head: nn.Sequential) -> nn.Sequential:
    """Zero a head's last Linear: it outputs exactly 0 until trained (a residual on a physical prior)."""
    with torch.no_grad():
        head[-1].weight.zero_()
        head[-1].bias.zero_()
    return head


class DecoderCell(nn.Module):
    """One closed-loop decoder step: [MLP(state ⊕ CP/r), encoder output t+1] -> LSTMCell -> raw head.

    forward(state (B, 13), contacts_r (B, K, 3), enc_next (B, H), hc) -> (raw (B, n_out), hc); n_out = 3K
    per-finger vectors (the paper's head), or 6 for a net wrench (``residual``: its last layer starts at
    zero, so the prior it corrects is the model at initialisation).
    """

    def __init__(self, hidden: int, state_embed: int, mlp_hidden: int, dropout: float, k: int = 5,
                 n_out: int | None = None, residual: bool = False, n_extra: int = 0, contacts_in: bool = True):
        super().__init__()
        self.k = k
        self.contacts_in = contacts_in  # False: the state input leaves the contacts out
        self.state = mlp(13 + (3 * k if contacts_in else 0) + n_extra, mlp_hidden, state_embed, dropout)
        self.cell = nn.LSTMCell(state_embed + hidden, hidden)
        self.head = mlp(hidden, mlp_hidden, 3 * k if n_out is None else n_out, dropout)
        if residual:
            zero_last(self.head)

    def _state_input(self, state, contacts_r, extra):
        parts = [state.float()] + ([contacts_r.flatten(1).float()] if self.contacts_in else [])
        return torch.cat(parts if extra is None else [*parts, extra.float()], -1)

    def forward(self, state, contacts_r, enc_next, hc, extra=None):
        """``extra`` (B, n_extra): more of the simulated state's description (the projected keypoints)."""
        e = self.state(self._state_input(state, contacts_r, extra))
        h, c = self.cell(torch.cat([e, enc_next], -1), hc)
        return self.head(h), (h, c)

    def unroll(self, enc):
        """The same steps, faster, for a whole rollout over the encoder outputs ``enc`` (B, T, H):
        returns ``step(t, state, contacts_r, hc)`` = ``forward(state, contacts_r, enc[:, t + 1], hc)``.

        The LSTM cell's gates W_ih·[e, enc_{t+1}] + W_hh·h + b are split: the encoder's part of every
        step is one GEMM up front, and the state MLP's last Linear (e = W·a + b, a 100 wide at the
        paper's widths) is folded into W_ih, so each step multiplies a, not e (the same gates; the
        cell's arithmetic is ``nn.LSTMCell``'s, gate order i, f, g, o)."""
        cell, lin = self.cell, self.state[-1]
        w_e, w_x = cell.weight_ih[:, :lin.out_features], cell.weight_ih[:, lin.out_features:]
        pre = F.linear(enc[:, 1:], w_x, cell.bias_ih + cell.bias_hh)  # (B, T-1, 4H)
        if lin.in_features < lin.out_features:
            front, w_in = self.state[:-1], w_e @ lin.weight
            pre = pre + w_e @ lin.bias
        else:
            front, w_in = self.state, w_e

        def step(t, state, contacts_r, hc, extra=None):
            a = front(self._state_input(state, contacts_r, extra))
            h, c = hc
            gates = torch.addmm(torch.addmm(pre[:, t], a, w_in.t()), h, cell.weight_hh.t())
            i, f, g, o = gates.chunk(4, 1)
            c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
            h = torch.sigmoid(o) * torch.tanh(c)
            return self.head(h), (h, c)

        return step


class ForceRegressor(nn.Module):
    """Open loop (the L_force baseline): MLP([encoder out_t, MLP(CP/r)]) per frame t = 1..T-1.

    forward(enc (B, T, H), contacts_r (B, K, 3)) -> raw (B, T-1, n_out) (n_out, residual: as
    :class:`DecoderCell`).
    """

    def __init__(self, hidden: int, state_embed: int, mlp_hidden: int, dropout: float, k: int = 5,
                 n_out: int | None = None, residual: bool = False):
        super().__init__()
        self.k = k
        self.cp = mlp(3 * k, mlp_hidden, state_embed, dropout)
        self.head = mlp(hidden + state_embed, mlp_hidden, 3 * k if n_out is None else n_out, dropout)
        if residual:
            zero_last(self.head)

    def forward(self, enc, contacts_r):
        e = self.cp(contacts_r.flatten(1).float())[:, None].expand(-1, enc.shape[1] - 1, -1)
        return self.head(torch.cat([enc[:, 1:], e], -1))


class InitialStateHead(nn.Module):
    """The initial state from the first three frames' 2D keypoint annotations and the object's 3D keypoints.

    The authors' ``PredictInitPoseAndForce`` used frame 0's keypoints for the pose and set v = ω = 0; here
    frames 0..2 also give the velocities. Output: (B, 13) = mean + scale ⊙ MLP(input), q normalised;
    ``mean``/``scale`` are buffers set from the training split (:meth:`set_stats`).
    forward(kp_norm (B, 3, N, 2) px / (1920, 1080), visible (B, 3, N), keypoints_r (B, N, 3)) -> (B, 13).
    """

    def __init__(self, mlp_hidden: int, dropout: float, n: int = 10):
        super().__init__()
        self.net = mlp(3 * n * 3 + n * 3, mlp_hidden, 13, dropout)
        self.register_buffer("mean", torch.zeros(13))
        self.register_buffer("scale", torch.ones(13))
        with torch.no_grad():
            self.net[-1].weight.mul_(0.01)
            self.net[-1].bias.zero_()

    def set_stats(self, states0: torch.Tensor) -> None:
        self.mean.copy_(states0.float().mean(0))
        self.scale.copy_(states0.float().std(0).clamp_min(1e-3))

    def forward(self, kp_norm, visible, keypoints_r):
        x = torch.cat([kp_norm.flatten(1).float(), visible.flatten(1).float(), keypoints_r.flatten(1).float()], -1)
        s = self.mean + self.scale * self.net(x)
        q = s[:, 3:7] / s[:, 3:7].norm(dim=-1, keepdim=True).clamp_min(1e-6)
        return torch.cat([s[:, :3], q, s[:, 7:]], -1)


def soft_surface(points_r, surface_r, surface_normals, temperature: float):
    """Differentiable projection onto the surface: a softmax over surface samples by distance.

    Args:
        points_r: (B, K, 3) raw points, units of the radius; surface_r (B, S, 3) samples, same units;
        surface_normals: (B, S, 3) inward unit normals; temperature: softmax width, units of the radius.
    Returns:
        points (B, K, 3) (convex combinations of nearby samples), normals (B, K, 3) unit.
    """
    d2 = ((points_r[:, :, None] - surface_r[:, None]) ** 2).sum(-1)  # (B, K, S)
    w = torch.softmax(-d2 / temperature ** 2, dim=-1)
    pts = w @ surface_r
    n = w @ surface_normals
    return pts, n / n.norm(dim=-1, keepdim=True).clamp_min(1e-9)


def cone_forces(raw, normals_world, mu: float):
    """Forces that push and lie inside the friction cone by construction.

    raw (..., 3) = (a, b1, b2): normal magnitude softplus(a) ≥ 0 along the inward normal, tangential
    vector b in the contact's tangent plane with magnitude μ·softplus(a)·tanh(|b|) < μ·normal.
    normals_world (..., 3) unit inward. Returns (..., 3), in the raw head's units.
    """
    frames = contact_frames(normals_world)
    n, t1, t2 = frames[..., 0], frames[..., 1], frames[..., 2]
    fn = F.softplus(raw[..., 0:1])
    b = raw[..., 1:3]
    bn = (b * b).sum(-1, keepdim=True).add(1e-12).sqrt()
    tang = b * (torch.tanh(bn) / bn)
    return fn * n + mu * fn * (tang[..., 0:1] * t1 + tang[..., 1:2] * t2)
