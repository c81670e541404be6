"""A 1×1 convolution of per-frame feature maps as chunked GEMMs, reading float16 cached features directly.

Why: the frame embedding is a 1×1 conv of (B·T, 512, 7, 7) features (640 frames at batch 64). As an
mkldnn convolution it first needs the features as one float32 tensor (64 MB at the paper's batch, which
glibc maps fresh and page-faults every step), standardised in another pass of the same size, and the
convolution itself ran at a fraction of a GEMM's speed here. This computes the same numbers (to float
rounding) as channels-last GEMMs over chunks of frames: each chunk's features are converted and
transposed into one small reused buffer, and the backward converts them again instead of keeping a
float32 copy alive (the input is saved as it came, float16 from the cache).

``pointwise_conv(x (N, C, S), weight (E, C), bias (E, S)) -> (N, E, S)`` float32 (S = h·w, the bias may
vary over the map: a standardisation folded into the weights leaves one); differentiable w.r.t. all
three (x only when it requires grad, e.g. fine-tuning). Used on the CPU, where it was measured; other
devices run torch's convolution (:func:`learn.parts.embed_frames`).
"""

from __future__ import annotations

import torch

CHUNK = 256  # frames per GEMM: 256 · 49 · 512 float32 = 25.7 MB, under glibc's 32 MiB mmap threshold; few
# chunks, since each op is an OpenMP region and a region stalls while a thread of its team is descheduled


def pointwise_conv(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    return _Pointwise.apply(x, weight, bias)


def _chunks(n: int):
    return ((i, min(n, i + CHUNK)) for i in range(0, n, CHUNK))


class _Pointwise(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, weight, bias):
        n, c, s = x.shape
        e = weight.shape[0]
        out = weight.new_empty(n, e, s)
        buf = weight.new_empty(min(n, CHUNK), s, c)
        wt = weight.t()
        for i, j in _chunks(n):
            xc = buf[:j - i]
            xc.copy_(x[i:j].transpose(1, 2))  # (k, S, C) float32: one converting, transposing pass
            y = torch.mm(xc.view(-1, c), wt).view(j - i, s, e)
            torch.add(y.transpose(1, 2), bias, out=out[i:j])
        ctx.save_for_backward(x, weight)
        return out

    @staticmethod
    def backward(ctx, dy):
        x, weight = ctx.saved_tensors
        n, c, s = x.shape
        e = weight.shape[0]
        dw = torch.zeros_like(weight)
        buf = weight.new_empty(min(n, CHUNK), s, c)
        for i, j in _chunks(n):
            xc = buf[:j - i]
            xc.copy_(x[i:j].transpose(1, 2))
            dw.addmm_(dy[i:j].transpose(0, 1).reshape(e, -1), xc.view(-1, c))  # Σ over frames and map
        dx = torch.matmul(weight.t(), dy).to(x.dtype) if ctx.needs_input_grad[0] else None
        return dx, dw, dy.sum(0)
