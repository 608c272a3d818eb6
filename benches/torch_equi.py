"""The shipped `cpu-equi` decoder (Vector Neurons, exactly SE(3) bi-equivariant) in PyTorch on
CPU, op for op: the speed twin of the Rust `decoder-infer` / `decoder-train` cases of
`benches/model.rs` (as ../shared/bench/torch_reference.py is for the DGCNN `cpu-small`).

Same layer sizes and layout as src/model/{decoder,vn_embedding,vector_neurons,transformer}.rs:
VN features [.., 3, C] (channels last, one GEMM per VN linear map); the first edge convolution
mixes x_i, x_j, x_i × x_j with a [3, 2C] matrix on every edge; the later ones compute their own
and neighbour linear maps per point, then gather; VN leaky ReLU (slope 0.2, eps 1e-6), mean over
the k neighbours, a per-point VN leaky block; the global-mean mix, the frame (VN leaky + VN
linear to 3 vectors), the invariant read-out MLP; two cross transformers (pre-norm, the
reference LayerNorm with final norms, separate q/k/v/o projections); the heads, softplus (or
softmax-sigmoid) weights, and the residual through the other object's frame. Static kNN graph on
the centred (scaled) input, self included, no gradient. Random inputs, both objects with
`points_action` points, as the Rust case.

    python3 -m venv venv-torch && venv-torch/bin/pip install torch numpy
    venv-torch/bin/python benches/torch_equi.py --config assets/taxposed.json --mode train --batch 8
    venv-torch/bin/python benches/torch_equi.py --config assets/taxposed.json --mode infer --batch 16
    venv-torch/bin/python benches/torch_equi.py --mode gemm --gemm-n 1024   # torch's f32 gemm rate
    venv-torch/bin/python benches/torch_equi.py --mode count --batch 16     # torch's matmul count

Prints one line:
RESULT torch mode=… batch=… points=… width=… k=… threads=… median_ms=… min_ms=… params=…
(`--mode gemm`: RESULT torch gemm n=… threads=… median_ms=… min_ms=… gflops=…; `--mode count`:
the multiply-adds torch's FlopCounterMode sees in the matmuls of one forward and one
forward + backward, a check of the analytic count in benches/model.rs).
`cargo bench --bench model -- vs-torch cpu-equi` runs it beside the Rust cases.
"""
import argparse
import json
import math
import os
import statistics
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

SLOPE = 0.2  # VN leaky ReLU slope (vector_neurons.rs SLOPE)
DIRECTION_EPS = 1e-6  # added to |d|^2 (vector_neurons.rs DIRECTION_EPS)


def knn_flat(x, k):
    """x [B, N, C] -> flat neighbour indices b*N + j, [B*N*k], self included, no gradient."""
    b, n, _ = x.shape
    with torch.no_grad():
        inner = torch.matmul(x, x.transpose(1, 2))
        sq = (x * x).sum(-1, keepdim=True)
        neg = 2 * inner - sq - sq.transpose(1, 2)  # -|x_i - x_j|^2
        neg.diagonal(dim1=1, dim2=2).fill_(float("inf"))  # self first, as knn.rs
        idx = neg.topk(k, dim=-1).indices
        return (idx + torch.arange(b).view(b, 1, 1) * n).reshape(-1)


def vn_leaky_relu(q, d, vec_dim):
    dot = (q * d).sum(vec_dim, keepdim=True)
    dd = (d * d).sum(vec_dim, keepdim=True) + DIRECTION_EPS
    coef = (dot.clamp(max=0.0) / dd) * (1.0 - SLOPE)
    return q - d * coef


class VnLinear(nn.Module):
    """[.., 3, C_in] -> [.., 3, C_out], no bias."""

    def __init__(self, c_in, c_out):
        super().__init__()
        self.linear = nn.Linear(c_in, c_out, bias=False)

    def forward(self, x):
        return self.linear(x)


class VnLeaky(nn.Module):
    def __init__(self, c_in, c_out):
        super().__init__()
        self.linear = VnLinear(c_in, 2 * c_out)
        self.channels = c_out

    def forward(self, x):
        e = self.linear(x)
        c = self.channels
        return vn_leaky_relu(e[..., :c], e[..., c:], x.dim() - 2)


class VnPointEdge(nn.Module):
    """First edge convolution: x_i, x_j, x_i × x_j mixed by [3, 2C] on every edge."""

    def __init__(self, c):
        super().__init__()
        self.mix = nn.Parameter(torch.empty(3, 2 * c).uniform_(-1.0, 1.0))
        self.post = VnLeaky(c, c)
        self.channels = c

    def forward(self, points, idx, k):  # [B, N, 3] -> [B, N, 3, C]
        b, n, _ = points.shape
        c = self.channels
        xj = points.reshape(b * n, 3).index_select(0, idx).view(b, n, k, 3)
        xi = points.unsqueeze(2).expand(b, n, k, 3)
        cross = torch.linalg.cross(xi, xj, dim=3)
        edge = torch.stack([xi, xj, cross], 4).reshape(b * n * k * 3, 3)
        e = edge.matmul(self.mix).view(b, n, k, 3, 2 * c)
        h = vn_leaky_relu(e[..., :c], e[..., c:], 3).mean(2)
        return self.post(h)


class VnEdge(nn.Module):
    """Later edge convolution: P f_i + Q f_j computed per point, then gathered."""

    def __init__(self, c_in, c_out):
        super().__init__()
        self.own = VnLinear(c_in, 2 * c_out)
        self.neighbour = VnLinear(c_in, 2 * c_out)
        self.post = VnLeaky(c_out, c_out)
        self.channels = c_out

    def forward(self, f, idx, k):  # [B, N, 3, C_in] -> [B, N, 3, C_out]
        b, n = f.shape[:2]
        c = self.channels
        own = self.own(f).unsqueeze(2)
        nb = self.neighbour(f).reshape(b * n, 3 * 2 * c).index_select(0, idx).view(b, n, k, 3, 2 * c)
        e = own + nb
        h = vn_leaky_relu(e[..., :c], e[..., c:], 3).mean(2)
        return self.post(h)


class Mlp(nn.Module):
    def __init__(self, c_in, hidden, c_out):
        super().__init__()
        dims = [c_in] + list(hidden) + [c_out]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:]))

    def forward(self, x):
        last = len(self.layers) - 1
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < last:
                x = F.relu(x)
        return x


class VnEmbedding(nn.Module):
    def __init__(self, channels, k, width, extra):
        super().__init__()
        c0 = channels[0]
        self.first = VnPointEdge(c0)
        edges, c_in = [], c0
        for c in channels[1:]:
            edges.append(VnEdge(c_in, c))
            c_in = c
        self.edges = nn.ModuleList(edges)
        total, last = max(sum(channels), c0), c_in
        self.mix = VnLeaky(2 * total, 2 * last)
        self.frame_hidden = VnLeaky(2 * last, last)
        self.frame_out = VnLinear(last, 3)
        self.out = Mlp(3 * 2 * last + extra, [2 * width], width)
        self.k, self.extra = k, extra

    def forward(self, centred, extra):  # [B, N, 3], [B, N, E] -> [B, N, W], [B, 3, 3]
        b, n, _ = centred.shape
        k = min(self.k, n)
        idx = knn_flat(centred, k)
        f = self.first(centred, idx, k)
        feats = [f]
        for e in self.edges:
            f = e(f, idx, k)
            feats.append(f)
        f = torch.cat(feats, 3)
        g = f.mean(1, keepdim=True).expand(b, n, 3, f.shape[3])
        v = self.mix(torch.cat([f, g], 3))
        c2 = v.shape[3]
        frame = self.frame_out(self.frame_hidden(v.mean(1))).reshape(b, 3, 3)
        inv = v.transpose(2, 3).reshape(b, n * c2, 3).matmul(frame).reshape(b, n, c2 * 3)
        if extra is not None and self.extra > 0:
            inv = torch.cat([inv, extra], 2)
        return self.out(inv), frame


class RefLayerNorm(nn.Module):
    """gamma (x - mean) / (std + 1e-6) + beta, unbiased std (layers.rs RefLayerNorm)."""

    def __init__(self, c):
        super().__init__()
        self.gamma = nn.Parameter(torch.ones(c))
        self.beta = nn.Parameter(torch.zeros(c))

    def forward(self, x):
        var, mean = torch.var_mean(x, dim=2, keepdim=True, correction=1)
        return (x - mean) / (var.sqrt() + 1e-6) * self.gamma + self.beta


class Attention(nn.Module):
    def __init__(self, width, heads):
        super().__init__()
        self.query, self.key = nn.Linear(width, width), nn.Linear(width, width)
        self.value, self.output = nn.Linear(width, width), nn.Linear(width, width)
        self.heads = heads

    def split(self, x):
        b, l, w = x.shape
        return x.view(b, l, self.heads, w // self.heads).transpose(1, 2)

    def forward(self, query, context, weights):
        b, lq, w = query.shape
        q = self.split(self.query(query))
        k = self.split(self.key(context))
        v = self.split(self.value(context))
        avg = None
        if weights:
            scores = q.matmul(k.transpose(2, 3)) / math.sqrt(w / self.heads)
            att = torch.softmax(scores, 3)
            ctx = att.matmul(v)
            avg = att.mean(1)
        else:  # burn's fused `attention` module op
            ctx = F.scaled_dot_product_attention(q, k, v)
        ctx = ctx.transpose(1, 2).reshape(b, lq, w)
        return self.output(ctx), avg


class FeedForward(nn.Module):
    def __init__(self, width, ff):
        super().__init__()
        self.inner, self.outer = nn.Linear(width, ff), nn.Linear(ff, width)

    def forward(self, x):
        return self.outer(F.relu(self.inner(x)))


class CrossTransformer(nn.Module):
    def __init__(self, width, heads, ff):
        super().__init__()
        self.enc_norm_attn, self.enc_attn = RefLayerNorm(width), Attention(width, heads)
        self.enc_norm_ff, self.enc_ff = RefLayerNorm(width), FeedForward(width, ff)
        self.enc_norm_out = RefLayerNorm(width)
        self.dec_norm_self, self.dec_self = RefLayerNorm(width), Attention(width, heads)
        self.dec_norm_cross, self.dec_cross = RefLayerNorm(width), Attention(width, heads)
        self.dec_norm_ff, self.dec_ff = RefLayerNorm(width), FeedForward(width, ff)
        self.dec_norm_out = RefLayerNorm(width)

    def forward(self, own, other, weights):
        h = self.enc_norm_attn(other)
        m = other + self.enc_attn(h, h, False)[0]
        m = m + self.enc_ff(self.enc_norm_ff(m))
        memory = self.enc_norm_out(m)
        h = self.dec_norm_self(own)
        x = own + self.dec_self(h, h, False)[0]
        cross, att = self.dec_cross(self.dec_norm_cross(x), memory, weights)
        x = x + cross
        x = x + self.dec_ff(self.dec_norm_ff(x))
        return self.dec_norm_out(x), att


class Decoder(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        vn = cfg.get("vector_neurons")
        if vn is None:
            raise SystemExit("torch_equi.py: the config has no vector_neurons (DGCNN decoder: "
                             "use ../shared/bench/torch_reference.py)")
        extra = 0 if cfg["variant"] == "TaxPose" else 1
        w, k = cfg["width"], cfg["k"]
        self.vn_action = VnEmbedding(cfg["edge_channels"], k, w, extra)
        self.vn_anchor = VnEmbedding(cfg["edge_channels"], k, w, extra)
        self.tf_action = CrossTransformer(w, cfg["heads"], cfg["ff"])
        self.tf_anchor = CrossTransformer(w, cfg["heads"], cfg["ff"])
        self.head_action = Mlp(w, cfg["head_hidden"], 4)
        self.head_anchor = Mlp(w, cfg["head_hidden"], 4)
        self.scale = float(vn["scale_per_m"])
        self.softplus = vn["weights"] == "Softplus"

    def weights(self, logits):  # [B, N]
        if self.softplus:
            w = F.softplus(logits) + 1e-4
            return w / w.sum(1, keepdim=True)
        return torch.softmax(torch.sigmoid(logits), 1)

    def embed(self, emb, obj):
        dist = obj["distance"]
        return emb(obj["centred"] * self.scale, None if dist is None else dist * self.scale)

    def forward(self, action, anchor):
        ea, frame_a = self.embed(self.vn_action, action)
        eb, frame_b = self.embed(self.vn_anchor, anchor)
        ta, sa = self.tf_action(ea, eb, True)
        tb, sb = self.tf_anchor(eb, ea, True)
        ha = self.head_action(ea + ta)
        hb = self.head_anchor(eb + tb)
        corr_a = sa.matmul(anchor["points"]) - action["points"]
        corr_b = sb.matmul(action["points"]) - anchor["points"]
        # The action's residual turns with the anchor's frame, and the other way round.
        flow_action = corr_a + ha[..., :3].matmul(frame_b.transpose(1, 2)) / self.scale
        flow_anchor = corr_b + hb[..., :3].matmul(frame_a.transpose(1, 2)) / self.scale
        return flow_action, flow_anchor, self.weights(ha[..., 3]), self.weights(hb[..., 3])


def timed(warmup, runs, step):
    times = []
    for it in range(warmup + runs):
        t0 = time.perf_counter()
        step()
        if it >= warmup:
            times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times), min(times)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="assets/taxposed.json", help="a JSON ModelConfig")
    p.add_argument("--mode", choices=["infer", "train", "gemm", "count"], default="infer")
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--points", type=int, default=None, help="points per object (default: points_action)")
    p.add_argument("--threads", type=int, default=int(os.environ.get("RAYON_NUM_THREADS", "1")))
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--runs", type=int, default=7)
    p.add_argument("--gemm-n", type=int, default=1024, help="--mode gemm: n of the n×n×n matmul")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:
        pass
    torch.manual_seed(0)

    if a.mode == "gemm":
        n = a.gemm_n
        x, y = torch.randn(n, n), torch.randn(n, n)
        with torch.inference_mode():
            med, mn = timed(a.warmup, a.runs, lambda: torch.matmul(x, y))
        print(f"RESULT torch gemm n={n} threads={a.threads} median_ms={med:.2f} min_ms={mn:.2f} "
              f"gflops={2 * n ** 3 / (med * 1e6):.1f}")
        return

    with open(a.config) as f:
        cfg = json.load(f)
    model = Decoder(cfg)
    params = sum(t.numel() for t in model.parameters())
    n = a.points or cfg["points_action"]
    has_latent = cfg["variant"] != "TaxPose"

    def obj():
        return {
            "centred": torch.randn(a.batch, n, 3),
            "distance": torch.randn(a.batch, n, 1).abs() if has_latent else None,
            "points": torch.randn(a.batch, n, 3),
        }

    xa, xb = obj(), obj()
    # burn's AdamConfig::new(): betas 0.9 / 0.999, epsilon 1e-5, no weight decay.
    opt = torch.optim.Adam(model.parameters(), lr=1e-4, eps=1e-5)
    model.train(a.mode == "train")

    def loss():
        return sum((t ** 2).sum() for t in model(xa, xb))

    def train_step():
        opt.zero_grad(set_to_none=True)
        loss().backward()
        opt.step()

    def infer_step():
        with torch.inference_mode():
            float(loss())

    if a.mode == "count":
        from torch.utils.flop_counter import FlopCounterMode

        with FlopCounterMode(display=False) as fwd, torch.no_grad():
            loss()
        with FlopCounterMode(display=False) as both:
            loss().backward()
        print(f"RESULT torch count batch={a.batch} points={n} fwd_gmac={fwd.get_total_flops() / 2e9:.4f} "
              f"fwd_bwd_gmac={both.get_total_flops() / 2e9:.4f} config={cfg['name']}")
        return
    med, mn = timed(a.warmup, a.runs, train_step if a.mode == "train" else infer_step)
    print(f"RESULT torch mode={a.mode} batch={a.batch} points={n} width={cfg['width']} k={cfg['k']} "
          f"threads={a.threads} median_ms={med:.1f} min_ms={mn:.1f} params={params} config={cfg['name']}")


if __name__ == "__main__":
    main()
