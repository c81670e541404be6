"""An LSTM layer whose input is a per-step part and a per-sequence part: ``[x_t, s]`` with s constant in t.

Why: the encoders' first layer reads ``[frame embedding_t, pose embedding]`` (3,136 + 512 wide at the
paper's widths) where the pose embedding is the same at every frame. ``torch.lstm`` multiplies the whole
3,648-wide input at each of the T frames, forward and in both backward products; here the pose's share
of the gates, W_s·s, is one product per *sequence* (and its gradients sums over t first), which removes
1 − 1/T of 14 % of the layer's largest GEMMs. The layer is written out (one input GEMM for all steps, the
recurrence step by step, then the weight gradients as one GEMM each), which measured no slower than
mkldnn's fused layer at these sizes on one core.

The maths is ``torch.lstm``'s (gate order i, f, g, o; c_t = f·c_{t-1} + i·g, h_t = o·tanh(c_t); zero
initial state), so the numbers equal ``torch.lstm`` on ``cat([x_t, s])`` to float rounding
(``tests/learn/test_learn_speed.py``). Used on the CPU, where it was measured; other devices run
torch's LSTM (:meth:`learn.parts.SequenceEncoder.recur`).
"""

from __future__ import annotations

import torch


def lstm_layer(x, s, w_ih, w_hh, b_ih, b_hh):
    """One LSTM layer from a zero state over ``[x_t, s]``.

    Args:
        x: (B, T, F) per-step input; s: (B, P) per-sequence input (P may be 0);
        w_ih (4H, F + P), w_hh (4H, H), b_ih (4H,), b_hh (4H,): ``nn.LSTM``'s layer weights.
    Returns:
        out (T, B, H) every step's h, time-major (``torch.lstm``'s layout without ``batch_first``), and
        c (B, H) the last cell state.
    """
    return _LSTMLayer.apply(x, s, w_ih, w_hh, b_ih, b_hh)


class _LSTMLayer(torch.autograd.Function):
    """The input GEMMs batch-major (rows of x as they come); gates, activations and states time-major
    (T, B, ·), so that every step's slice is contiguous."""

    @staticmethod
    def forward(ctx, x, s, w_ih, w_hh, b_ih, b_hh):
        b, t_len, f_in = x.shape
        hid = w_hh.shape[1]
        w_x, w_s = w_ih[:, :f_in], w_ih[:, f_in:]
        seq = torch.addmm(b_ih + b_hh, s, w_s.t())  # (B, 4H): the per-sequence share of every step's gates
        pre = torch.mm(x.reshape(b * t_len, f_in), w_x.t()).view(b, t_len, 4 * hid)
        acts = torch.add(pre.transpose(0, 1), seq)  # (T, B, 4H) pre-activations, activated in place below
        del pre
        cs, tcs, hs = (x.new_empty(t_len, b, hid) for _ in range(3))  # c_t, tanh(c_t), h_t
        w_hh_t = w_hh.t()
        for t in range(t_len):
            a = acts[t]
            if t:
                a.addmm_(hs[t - 1], w_hh_t)
            i, f, g, o = a.split(hid, 1)
            a[:, :2 * hid].sigmoid_()
            g.tanh_()
            o.sigmoid_()
            torch.mul(i, g, out=cs[t])
            if t:
                cs[t].addcmul_(f, cs[t - 1])
            torch.tanh(cs[t], out=tcs[t])
            torch.mul(o, tcs[t], out=hs[t])
        ctx.save_for_backward(x, s, w_ih, w_hh, acts, cs, tcs, hs)
        return hs, cs[-1].clone()

    @staticmethod
    def backward(ctx, d_out, d_c):
        x, s, w_ih, w_hh, acts, cs, tcs, hs = ctx.saved_tensors
        t_len, b, hid = hs.shape
        f_in = x.shape[2]
        i, f, g, o = acts.split(hid, 2)
        # d gates = [dc, dc, dc, dh] * p, with p the activations' derivatives times the other factor
        p = torch.empty_like(acts)
        pi, pf, pg, po = p.split(hid, 2)
        torch.mul(g, i * (1 - i), out=pi)
        pf[0].zero_()  # c_{-1} = 0
        torch.mul(cs[:-1], f[1:] * (1 - f[1:]), out=pf[1:])
        torch.mul(i, 1 - g * g, out=pg)
        torch.mul(tcs, o * (1 - o), out=po)
        q = o * (1 - tcs * tcs)  # dc_t += dh_t · q_t
        dg = torch.empty_like(acts)
        dh = dc = None
        for t in reversed(range(t_len)):
            dh_t = d_out[t] if d_out is not None else hs.new_zeros(b, hid)
            if dh is not None:
                dh_t = dh_t + dh
            dc_t = dh_t * q[t]
            if dc is not None:
                dc_t.addcmul_(dc, f[t + 1])
            elif d_c is not None:
                dc_t += d_c
            dgt = dg[t].view(b, 4, hid)
            torch.mul(p[t].view(b, 4, hid)[:, :3], dc_t[:, None], out=dgt[:, :3])
            torch.mul(po[t], dh_t, out=dgt[:, 3])
            if t:
                dh = torch.mm(dg[t], w_hh)
            dc = dc_t
        dg_bm = dg.transpose(0, 1).reshape(b * t_len, 4 * hid)  # batch-major rows, as x's
        x2 = x.reshape(b * t_len, f_in)
        d_seq = dg.sum(0)  # (B, 4H)
        dx = torch.mm(dg_bm, w_ih[:, :f_in]).view(x.shape) if ctx.needs_input_grad[0] else None
        ds = torch.mm(d_seq, w_ih[:, f_in:]) if ctx.needs_input_grad[1] else None
        dw_ih = torch.cat([torch.mm(dg_bm.t(), x2), torch.mm(d_seq.t(), s)], 1)
        dw_hh = torch.mm(dg[1:].reshape(-1, 4 * hid).t(), hs[:-1].reshape(-1, hid))
        db = d_seq.sum(0)
        return dx, ds, dw_ih, dw_hh, db, db
