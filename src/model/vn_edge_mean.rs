//! The mean over a point's k neighbours of the Vector Neurons leaky ReLU of its edge features,
//! fused into one pass with a hand-written backward.
//!
//! Composed from burn's tensor ops, a VN edge convolution materialises the edge tensor
//! `[B, N, k, 3, 2C]` and about ten element-wise results of half its size (forward), and as many
//! again backward; on the CPU that memory traffic, not the multiply-adds, was most of a training
//! step. Here each edge's 2C vectors are formed in registers, the leaky ReLU applied and the
//! mean accumulated, so only `[B, N, 3, C]` is written; the backward recomputes each edge from
//! the same inputs.
//!
//! Two ways to form an edge (i, j), both `[3, 2C]` (C features, then C directions):
//! - [`edge_mean_split`]: `own_i + neighbour_j`, the later edge convolutions, whose linear maps
//!   are computed per point before gathering;
//! - [`edge_mean_points`]: `x_i w₀ + x_j w₁ + (x_i × x_j) w₂` from the points and a `[3, 2C]`
//!   mix, the first edge convolution.
//!
//! On the Flex backend (with or without autodiff) the fused kernel runs; on any other backend,
//! or under gradient checkpointing, the composed reference ([`composed_split`],
//! [`composed_points`]) does, with the same values. The tests hold the kernel to the reference
//! (forward to 1e-5, gradients against the reference's and against finite differences).

use super::lanes::{lane_dot, with_avx2};
use super::layers::{flex_op2, flex_tensor, flex_values};
use super::vector_neurons::vn_leaky_relu;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::flex::FlexTensor;
use burn::backend::Flex;
use burn::prelude::*;
use rayon::prelude::*;
use std::sync::Arc;

/// Added to ‖d‖² in the leaky ReLU (as [`vn_leaky_relu`]).
const DIRECTION_EPS: f32 = 1e-6;

/// 1 − slope of the VN leaky ReLU (slope 0.2, as [`vn_leaky_relu`]).
const BETA: f32 = 0.8;

/// Points per parallel task: fewer splits of the work (each point is only a few microseconds).
const ROWS_PER_TASK: usize = 64;

/// A static kNN graph, on the host (for the fused kernel) and as an index tensor (for the
/// composed reference).
#[derive(Clone, Debug)]
pub struct EdgeGraph {
    /// `[B·N·k]` flat indices (`b·N + j`) of each point's k neighbours, all in the point's own
    /// batch item.
    pub host: Arc<Vec<u32>>,
    /// The same indices as a tensor on the model's device.
    pub tensor: Tensor<1, Int>,
    /// Batch items B.
    pub batch: usize,
    /// Points per item N.
    pub points: usize,
    /// Neighbours per point k.
    pub k: usize,
}

impl EdgeGraph {
    /// A graph from flat indices `[B·N·k]` (each within its point's batch item).
    pub fn new(indices: &[usize], batch: usize, points: usize, k: usize, device: &Device) -> Self {
        let host: Vec<u32> = indices.iter().map(|&i| i as u32).collect();
        let data: Vec<i32> = indices.iter().map(|&i| i as i32).collect();
        let n = data.len();
        Self {
            host: Arc::new(host),
            tensor: Tensor::from_data(TensorData::new(data, [n]), device),
            batch,
            points,
            k,
        }
    }
}

/// `own` `[B, N, 3, 2C]` and `neighbour` `[B, N, 3, 2C]` → `[B, N, 3, C]`: for each point i, the
/// mean over its neighbours j of `vn_leaky_relu(q, d)` with `[q | d] = own_i + neighbour_j`.
pub fn edge_mean_split(own: Tensor<4>, neighbour: Tensor<4>, graph: &EdgeGraph) -> Tensor<4> {
    fused_split(&own, &neighbour, graph).unwrap_or_else(|| composed_split(own, neighbour, graph))
}

/// The fused kernel of [`edge_mean_split`], where it applies (Flex, with or without autodiff
/// without checkpointing); `None` elsewhere.
fn fused_split(own: &Tensor<4>, neighbour: &Tensor<4>, graph: &EdgeGraph) -> Option<Tensor<4>> {
    let [b, n, _, c2] = own.dims();
    flex_op2(own, neighbour, SplitBackward, |own, neighbour| {
        let state = SplitState {
            own,
            neighbour,
            graph: host_graph(graph),
        };
        let out = flex_tensor(split_forward(&state), Shape::new([b, n, 3, c2 / 2]));
        (out, state)
    })
}

/// `points` `[B, N, 3]` and `mix` `[3, 2C]` → `[B, N, 3, C]`: for each point i, the mean over its
/// neighbours j of `vn_leaky_relu(q, d)` with `[q | d]` = `x_i mix₀ + x_j mix₁ + (x_i × x_j) mix₂`
/// (row s of `mix` weighs the s-th vector, for each of the 3 vector components).
pub fn edge_mean_points(points: Tensor<3>, mix: Tensor<2>, graph: &EdgeGraph) -> Tensor<4> {
    fused_points(&points, &mix, graph).unwrap_or_else(|| composed_points(points, mix, graph))
}

/// The fused kernel of [`edge_mean_points`], where it applies; `None` elsewhere.
fn fused_points(points: &Tensor<3>, mix: &Tensor<2>, graph: &EdgeGraph) -> Option<Tensor<4>> {
    let [b, n, _] = points.dims();
    let c2 = mix.dims()[1];
    flex_op2(points, mix, PointsBackward, |points, mix| {
        let state = PointsState {
            points,
            mix,
            graph: host_graph(graph),
        };
        let out = flex_tensor(points_forward(&state), Shape::new([b, n, 3, c2 / 2]));
        (out, state)
    })
}

/// The composed reference of [`edge_mean_split`], from burn's tensor ops (any backend).
pub fn composed_split(own: Tensor<4>, neighbour: Tensor<4>, graph: &EdgeGraph) -> Tensor<4> {
    let [b, n, _, c2] = own.dims();
    let (c, k) = (c2 / 2, graph.k);
    let nb = neighbour
        .reshape([b * n, 3 * c2])
        .select(0, graph.tensor.clone())
        .reshape([b, n, k, 3, c2]);
    let e = own.unsqueeze_dim::<5>(2) + nb;
    vn_leaky_relu(e.clone().narrow(4, 0, c), e.narrow(4, c, c), 3)
        .mean_dim(2)
        .reshape([b, n, 3, c])
}

/// The composed reference of [`edge_mean_points`], from burn's tensor ops (any backend).
pub fn composed_points(points: Tensor<3>, mix: Tensor<2>, graph: &EdgeGraph) -> Tensor<4> {
    let [b, n, _] = points.dims();
    let (c2, k) = (mix.dims()[1], graph.k);
    let c = c2 / 2;
    let xj = points
        .clone()
        .reshape([b * n, 3])
        .select(0, graph.tensor.clone())
        .reshape([b, n, k, 3]);
    let xi = points.unsqueeze_dim::<4>(2).expand([b, n, k, 3]);
    let cross = xi.clone().cross(xj.clone(), 3);
    // [B, N, k, 3 (vector), 3 (x_i, x_j, x_i × x_j)] × [3, 2C]
    let edge = Tensor::stack::<5>(vec![xi, xj, cross], 4).reshape([b * n * k * 3, 3]);
    let e = edge.matmul(mix).reshape([b, n, k, 3, c2]);
    vn_leaky_relu(e.clone().narrow(4, 0, c), e.narrow(4, c, c), 3)
        .mean_dim(2)
        .reshape([b, n, 3, c])
}

/// The graph's host side, shared by the forward and the backward.
#[derive(Clone, Debug)]
struct HostGraph {
    indices: Arc<Vec<u32>>,
    batch: usize,
    points: usize,
    k: usize,
}

fn host_graph(g: &EdgeGraph) -> HostGraph {
    HostGraph {
        indices: g.host.clone(),
        batch: g.batch,
        points: g.points,
        k: g.k,
    }
}

/// The leaky ReLU of one channel: `q`, `d` the 3-vectors; returns the output vector.
#[inline(always)]
fn leaky(q: [f32; 3], d: [f32; 3]) -> [f32; 3] {
    let dot = q[0] * d[0] + q[1] * d[1] + q[2] * d[2];
    let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + DIRECTION_EPS;
    let coef = dot.min(0.0) / dd * BETA;
    [q[0] - d[0] * coef, q[1] - d[1] * coef, q[2] - d[2] * coef]
}

/// The leaky ReLU's backward for one channel: from the output gradient `g`, the gradients of
/// `q` and `d`.
#[inline(always)]
fn leaky_backward(q: [f32; 3], d: [f32; 3], g: [f32; 3]) -> ([f32; 3], [f32; 3]) {
    let dot = q[0] * d[0] + q[1] * d[1] + q[2] * d[2];
    // Where ⟨q, d⟩ ≥ 0 the output is q: gradient g to q, none to d (m = 0), branch-free.
    let m = if dot < 0.0 { BETA } else { 0.0 };
    let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + DIRECTION_EPS;
    let gdot = g[0] * d[0] + g[1] * d[1] + g[2] * d[2];
    let a = m * gdot / dd;
    let b = m * dot / dd;
    let c = 2.0 * m * dot * gdot / (dd * dd);
    let mut gq = [0.0; 3];
    let mut gd = [0.0; 3];
    for u in 0..3 {
        gq[u] = g[u] - a * d[u];
        gd[u] = -(a * q[u] + b * g[u]) + c * d[u];
    }
    (gq, gd)
}

/// One edge's leaky ReLU, accumulated: `e` `[3, 2C]` (C features, then C directions) →
/// `acc[v·C + ch] += out_v` for each channel. Written over channel slices so it vectorises.
#[inline(always)]
pub(super) fn accumulate_leaky(e: &[f32], acc: &mut [f32]) {
    let c2 = e.len() / 3;
    let c = c2 / 2;
    let (e0, rest) = e.split_at(c2);
    let (e1, e2) = rest.split_at(c2);
    let (a0, rest) = acc.split_at_mut(c);
    let (a1, a2) = rest.split_at_mut(c);
    for ch in 0..c {
        let o = leaky(
            [e0[ch], e1[ch], e2[ch]],
            [e0[c + ch], e1[c + ch], e2[c + ch]],
        );
        a0[ch] += o[0];
        a1[ch] += o[1];
        a2[ch] += o[2];
    }
}

/// One edge's leaky-ReLU backward: `e` `[3, 2C]`, the output gradient `go` `[3, C]` times
/// `scale` → the edge gradient `ge` `[3, 2C]` (overwritten).
#[inline(always)]
pub(super) fn edge_gradient(e: &[f32], go: &[f32], scale: f32, ge: &mut [f32]) {
    let c2 = e.len() / 3;
    let c = c2 / 2;
    let (e0, rest) = e.split_at(c2);
    let (e1, e2) = rest.split_at(c2);
    let (g0, rest) = go.split_at(c);
    let (g1, g2) = rest.split_at(c);
    let (r0, rest) = ge.split_at_mut(c2);
    let (r1, r2) = rest.split_at_mut(c2);
    for ch in 0..c {
        let (gq, gd) = leaky_backward(
            [e0[ch], e1[ch], e2[ch]],
            [e0[c + ch], e1[c + ch], e2[c + ch]],
            [g0[ch] * scale, g1[ch] * scale, g2[ch] * scale],
        );
        r0[ch] = gq[0];
        r1[ch] = gq[1];
        r2[ch] = gq[2];
        r0[c + ch] = gd[0];
        r1[c + ch] = gd[1];
        r2[c + ch] = gd[2];
    }
}

/// Whether every neighbour lies in its point's own batch item (so items can run in parallel).
fn neighbours_stay_in_item(g: &HostGraph) -> bool {
    let per_item = g.points * g.k;
    g.indices
        .chunks(per_item.max(1))
        .enumerate()
        .all(|(b, chunk)| {
            let (lo, hi) = (b * g.points, (b + 1) * g.points);
            chunk.iter().all(|&j| (lo..hi).contains(&(j as usize)))
        })
}

#[derive(Clone, Debug)]
struct SplitState {
    /// `[B·N, 3, 2C]`.
    own: FlexTensor,
    /// `[B·N, 3, 2C]`.
    neighbour: FlexTensor,
    graph: HostGraph,
}

with_avx2! {
fn split_forward(s: &SplitState) -> Vec<f32> {
    let own = flex_values(&s.own);
    let nb = flex_values(&s.neighbour);
    let (k, rows) = (s.graph.k, s.graph.batch * s.graph.points);
    let c2 = own.len() / (rows * 3).max(1);
    let c = c2 / 2;
    let inv_k = 1.0 / k as f32;
    let mut out = vec![0.0f32; rows * 3 * c];
    out.par_chunks_mut(3 * c)
        .enumerate()
        .with_min_len(ROWS_PER_TASK)
        .for_each_init(
            || vec![0.0f32; 3 * c2],
            |e, (i, acc)| {
                let oi = &own[i * 3 * c2..(i + 1) * 3 * c2];
                for &j in &s.graph.indices[i * k..(i + 1) * k] {
                    let nj = &nb[j as usize * 3 * c2..(j as usize + 1) * 3 * c2];
                    for ((x, a), b) in e.iter_mut().zip(oi).zip(nj) {
                        *x = a + b;
                    }
                    accumulate_leaky(e, acc);
                }
                acc.iter_mut().for_each(|a| *a *= inv_k);
            },
        );
    out
}
}

with_avx2! {
/// Gradients of `own` and `neighbour` (`[B·N, 3, 2C]` each) from the output's `[B·N, 3, C]`.
fn split_backward(s: &SplitState, grad: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let own = flex_values(&s.own);
    let nb = flex_values(&s.neighbour);
    let g = &s.graph;
    let rows = g.batch * g.points;
    let c2 = own.len() / (rows * 3).max(1);
    let c = c2 / 2;
    let inv_k = 1.0 / g.k as f32;
    let mut g_own = vec![0.0f32; own.len()];
    let mut g_nb = vec![0.0f32; nb.len()];
    let w = 3 * c2;
    // Rows [lo, lo + count) of the output; neighbour gradients land at `j − nb_offset`.
    let run = |lo: usize, count: usize, g_own: &mut [f32], g_nb: &mut [f32], nb_offset: usize| {
        let mut e = vec![0.0f32; w];
        let mut ge = vec![0.0f32; w];
        for i in lo..lo + count {
            let oi = &own[i * w..(i + 1) * w];
            let gi = &grad[i * 3 * c..(i + 1) * 3 * c];
            for &j in &g.indices[i * g.k..(i + 1) * g.k] {
                let j = j as usize;
                let nj = &nb[j * w..(j + 1) * w];
                for ((x, a), b) in e.iter_mut().zip(oi).zip(nj) {
                    *x = a + b;
                }
                edge_gradient(&e, gi, inv_k, &mut ge);
                let go = &mut g_own[(i - lo) * w..(i - lo + 1) * w];
                go.iter_mut().zip(&ge).for_each(|(a, x)| *a += x);
                let jr = j - nb_offset;
                let gn = &mut g_nb[jr * w..(jr + 1) * w];
                gn.iter_mut().zip(&ge).for_each(|(a, x)| *a += x);
            }
        }
    };
    if neighbours_stay_in_item(g) {
        let item = g.points * w;
        g_own
            .par_chunks_mut(item.max(1))
            .zip(g_nb.par_chunks_mut(item.max(1)))
            .enumerate()
            .for_each(|(b, (go, gn))| run(b * g.points, g.points, go, gn, b * g.points));
    } else {
        run(0, rows, &mut g_own, &mut g_nb, 0);
    }
    (g_own, g_nb)
}
}

#[derive(Debug)]
struct SplitBackward;

impl Backward<Flex, 2> for SplitBackward {
    type State = SplitState;

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad = grads.consume::<Flex>(&ops.node);
        let [p_own, p_nb] = ops.parents;
        if p_own.is_none() && p_nb.is_none() {
            return;
        }
        let s = ops.state;
        let (g_own, g_nb) = split_backward(&s, &flex_values(&grad));
        if let Some(node) = p_own {
            grads.register::<Flex>(node.id, flex_tensor(g_own, s.own.layout().shape().clone()));
        }
        if let Some(node) = p_nb {
            let shape = s.neighbour.layout().shape().clone();
            grads.register::<Flex>(node.id, flex_tensor(g_nb, shape));
        }
    }
}

#[derive(Clone, Debug)]
struct PointsState {
    /// `[B·N, 3]`.
    points: FlexTensor,
    /// `[3, 2C]`.
    mix: FlexTensor,
    graph: HostGraph,
}

#[inline(always)]
fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn point(p: &[f32], i: usize) -> [f32; 3] {
    [p[3 * i], p[3 * i + 1], p[3 * i + 2]]
}

/// `out[v·2C + o] = x_i[v] w₀[o] + x_j[v] w₁[o] + (x_i × x_j)[v] w₂[o]`: one edge's `[3, 2C]`.
#[inline(always)]
fn point_edge(xi: [f32; 3], xj: [f32; 3], cr: [f32; 3], w: &[f32], out: &mut [f32]) {
    let c2 = w.len() / 3;
    let (w0, w1, w2) = (&w[..c2], &w[c2..2 * c2], &w[2 * c2..]);
    for v in 0..3 {
        let row = &mut out[v * c2..(v + 1) * c2];
        for o in 0..c2 {
            row[o] = xi[v] * w0[o] + xj[v] * w1[o] + cr[v] * w2[o];
        }
    }
}

with_avx2! {
fn points_forward(s: &PointsState) -> Vec<f32> {
    let p = flex_values(&s.points);
    let w = flex_values(&s.mix);
    let g = &s.graph;
    let c2 = w.len() / 3;
    let c = c2 / 2;
    let inv_k = 1.0 / g.k as f32;
    let rows = g.batch * g.points;
    let mut out = vec![0.0f32; rows * 3 * c];
    out.par_chunks_mut(3 * c)
        .enumerate()
        .with_min_len(ROWS_PER_TASK)
        .for_each_init(
            || vec![0.0f32; 3 * c2],
            |e, (i, acc)| {
                let xi = point(&p, i);
                for &j in &g.indices[i * g.k..(i + 1) * g.k] {
                    let xj = point(&p, j as usize);
                    point_edge(xi, xj, cross(xi, xj), &w, e);
                    accumulate_leaky(e, acc);
                }
                acc.iter_mut().for_each(|a| *a *= inv_k);
            },
        );
    out
}
}

with_avx2! {
/// Gradients of `points` `[B·N, 3]` and `mix` `[3, 2C]` from the output's `[B·N, 3, C]`.
///
/// Per edge only the cross-product term needs the edge itself; the x_i and x_j terms are
/// linear, so their edge gradients are summed per point first (`as_own`: over a point's
/// neighbours, `as_neighbour`: over the points that have it as a neighbour) and mixed once
/// per point.
fn points_backward(s: &PointsState, grad: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let p = flex_values(&s.points);
    let w = flex_values(&s.mix);
    let g = &s.graph;
    let c2 = w.len() / 3;
    let c = c2 / 2;
    let inv_k = 1.0 / g.k as f32;
    let rows = g.batch * g.points;
    let (w0, w1, w2) = (&w[..c2], &w[c2..2 * c2], &w[2 * c2..]);
    // Rows [lo, lo + count): point gradients land at `index − lo`; the mix gradient is partial.
    let run = |lo: usize, count: usize, g_p: &mut [f32], g_w: &mut [f32]| {
        let mut e = vec![0.0f32; 3 * c2];
        let mut ge = vec![0.0f32; 3 * c2];
        let mut as_own = vec![0.0f32; count * 3 * c2];
        let mut as_neighbour = vec![0.0f32; count * 3 * c2];
        for i in lo..lo + count {
            let xi = point(&p, i);
            let gi = &grad[i * 3 * c..(i + 1) * 3 * c];
            for &j in &g.indices[i * g.k..(i + 1) * g.k] {
                let j = j as usize;
                let xj = point(&p, j);
                let cr = cross(xi, xj);
                point_edge(xi, xj, cr, &w, &mut e);
                edge_gradient(&e, gi, inv_k, &mut ge);
                let own = &mut as_own[(i - lo) * 3 * c2..(i - lo + 1) * 3 * c2];
                own.iter_mut().zip(&ge).for_each(|(a, x)| *a += x);
                let nb = &mut as_neighbour[(j - lo) * 3 * c2..(j - lo + 1) * 3 * c2];
                nb.iter_mut().zip(&ge).for_each(|(a, x)| *a += x);
                let mut gcr = [0.0f32; 3];
                for v in 0..3 {
                    let row = &ge[v * c2..(v + 1) * c2];
                    gcr[v] = lane_dot(w2, row);
                    let gw2 = &mut g_w[2 * c2..];
                    gw2.iter_mut().zip(row).for_each(|(a, x)| *a += cr[v] * x);
                }
                // ⟨g, x_i × x_j⟩ = ⟨x_i, x_j × g⟩ = ⟨x_j, g × x_i⟩.
                let (ci, cj) = (cross(xj, gcr), cross(gcr, xi));
                for v in 0..3 {
                    g_p[3 * (i - lo) + v] += ci[v];
                    g_p[3 * (j - lo) + v] += cj[v];
                }
            }
        }
        for r in 0..count {
            let x = point(&p, lo + r);
            let own = &as_own[r * 3 * c2..(r + 1) * 3 * c2];
            let nb = &as_neighbour[r * 3 * c2..(r + 1) * 3 * c2];
            for v in 0..3 {
                let (ro, rn) = (&own[v * c2..(v + 1) * c2], &nb[v * c2..(v + 1) * c2]);
                g_p[3 * r + v] += lane_dot(w0, ro) + lane_dot(w1, rn);
                let (gw0, rest) = g_w.split_at_mut(c2);
                gw0.iter_mut().zip(ro).for_each(|(a, y)| *a += x[v] * y);
                rest[..c2]
                    .iter_mut()
                    .zip(rn)
                    .for_each(|(a, y)| *a += x[v] * y);
            }
        }
    };
    let mut g_p = vec![0.0f32; rows * 3];
    let mut g_w = vec![0.0f32; 3 * c2];
    if neighbours_stay_in_item(g) {
        let partial: Vec<Vec<f32>> = g_p
            .par_chunks_mut((g.points * 3).max(1))
            .enumerate()
            .map(|(b, gp)| {
                let mut gw = vec![0.0f32; 3 * c2];
                run(b * g.points, g.points, gp, &mut gw);
                gw
            })
            .collect();
        for gw in partial {
            g_w.iter_mut().zip(gw).for_each(|(a, b)| *a += b);
        }
    } else {
        run(0, rows, &mut g_p, &mut g_w);
    }
    (g_p, g_w)
}
}

#[derive(Debug)]
struct PointsBackward;

impl Backward<Flex, 2> for PointsBackward {
    type State = PointsState;

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad = grads.consume::<Flex>(&ops.node);
        let [p_points, p_mix] = ops.parents;
        if p_points.is_none() && p_mix.is_none() {
            return;
        }
        let s = ops.state;
        let (g_p, g_w) = points_backward(&s, &flex_values(&grad));
        if let Some(node) = p_points {
            let shape = s.points.layout().shape().clone();
            grads.register::<Flex>(node.id, flex_tensor(g_p, shape));
        }
        if let Some(node) = p_mix {
            grads.register::<Flex>(node.id, flex_tensor(g_w, s.mix.layout().shape().clone()));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::knn::knn_indices;
    use crate::model::layers::to_host;
    use crate::model::test_tensors::{max_abs_diff, normal};

    const B: usize = 2;
    const N: usize = 24;
    const K: usize = 6;
    const C: usize = 5;

    fn graph(points: &Tensor<3>) -> EdgeGraph {
        let host = to_host(points.clone());
        EdgeGraph::new(&knn_indices(&host, B, N, 3, K), B, N, K, &points.device())
    }

    fn max_abs<const D: usize>(a: Tensor<D>) -> f32 {
        to_host(a).iter().map(|x| x.abs()).fold(0.0, f32::max)
    }

    struct Inputs {
        points: Tensor<3>,
        mix: Tensor<2>,
        own: Tensor<4>,
        neighbour: Tensor<4>,
        /// Random output weights: the test loss is Σ out · r.
        weights: Tensor<4>,
    }

    fn inputs(device: &Device) -> Inputs {
        Inputs {
            points: normal([B, N, 3], 0.0, 1.0, 70, device),
            mix: normal([3, 2 * C], 0.0, 1.0, 71, device),
            own: normal([B, N, 3, 2 * C], 0.0, 1.0, 72, device),
            neighbour: normal([B, N, 3, 2 * C], 0.0, 1.0, 73, device),
            weights: normal([B, N, 3, C], 0.0, 1.0, 74, device),
        }
    }

    #[test]
    fn the_kernel_runs_on_flex_with_and_without_autodiff() {
        for device in [Device::flex(), Device::flex().autodiff()] {
            let x = inputs(&device);
            let g = graph(&x.points);
            assert!(fused_split(&x.own, &x.neighbour, &g).is_some());
            assert!(fused_points(&x.points, &x.mix, &g).is_some());
        }
    }

    #[test]
    fn the_forward_matches_the_composed_ops() {
        let device = Device::flex();
        let x = inputs(&device);
        let g = graph(&x.points);
        let fused = fused_split(&x.own, &x.neighbour, &g).expect("flex");
        let reference = composed_split(x.own.clone(), x.neighbour.clone(), &g);
        assert_eq!(fused.dims(), [B, N, 3, C]);
        assert!(max_abs(reference.clone()) > 0.1, "a non-trivial output");
        assert!(max_abs_diff(fused, reference) < 1e-5);
        let fused = fused_points(&x.points, &x.mix, &g).expect("flex");
        let reference = composed_points(x.points.clone(), x.mix.clone(), &g);
        assert!(max_abs(reference.clone()) > 0.1, "a non-trivial output");
        assert!(max_abs_diff(fused, reference) < 1e-5);
    }

    /// Gradients of Σ out · r for each input, through the fused kernel and through the
    /// composed ops.
    fn gradients(fused: bool) -> Vec<Tensor<2>> {
        let device = Device::flex().autodiff();
        let x = inputs(&device);
        let g = graph(&x.points);
        let (points, mix) = (x.points.require_grad(), x.mix.require_grad());
        let (own, neighbour) = (x.own.require_grad(), x.neighbour.require_grad());
        let (a, b) = if fused {
            (
                fused_split(&own, &neighbour, &g).expect("autodiff flex"),
                fused_points(&points, &mix, &g).expect("autodiff flex"),
            )
        } else {
            (
                composed_split(own.clone(), neighbour.clone(), &g),
                composed_points(points.clone(), mix.clone(), &g),
            )
        };
        let loss = (a * x.weights.clone()).sum() + (b * x.weights).sum();
        let grads = loss.backward();
        let flat = |t: Option<Tensor<4>>| t.expect("a gradient").reshape([B * N, 3 * 2 * C]);
        vec![
            flat(own.grad(&grads).map(|t| t.reshape([B, N, 3, 2 * C]))),
            flat(neighbour.grad(&grads).map(|t| t.reshape([B, N, 3, 2 * C]))),
            points.grad(&grads).expect("a gradient").reshape([B * N, 3]),
            mix.grad(&grads).expect("a gradient"),
        ]
        .into_iter()
        .map(|t| t.inner())
        .collect()
    }

    #[test]
    fn the_avx2_and_the_baseline_copies_give_the_same_bits() {
        let run = || {
            let device = Device::flex();
            let x = inputs(&device);
            let g = graph(&x.points);
            let split = fused_split(&x.own, &x.neighbour, &g).expect("flex");
            let points = fused_points(&x.points, &x.mix, &g).expect("flex");
            let mut values = vec![to_host(split.reshape([B * N, 3 * C]))];
            values.push(to_host(points.reshape([B * N, 3 * C])));
            values.extend(gradients(true).into_iter().map(to_host));
            values
        };
        match crate::model::lanes::both_copies(run) {
            Some((wide, base)) => assert_eq!(wide, base),
            None => eprintln!("no AVX2 on this CPU: one copy only, nothing to compare"),
        }
    }

    #[test]
    fn the_gradients_match_the_composed_ops() {
        let fused = gradients(true);
        let reference = gradients(false);
        for (name, (f, r)) in ["own", "neighbour", "points", "mix"]
            .iter()
            .zip(fused.into_iter().zip(reference))
        {
            let scale = max_abs(r.clone());
            assert!(scale > 1e-3, "{name}: a non-trivial gradient");
            let err = max_abs_diff(f, r);
            assert!(
                err <= 1e-4 * scale.max(1.0),
                "{name}: {err} against {scale}"
            );
        }
    }

    /// The directional derivative of Σ out · r along a random direction, by central
    /// differences on the fused forward, against the fused backward.
    #[test]
    fn the_gradients_match_finite_differences() {
        let device = Device::flex();
        let x = inputs(&device);
        let g = graph(&x.points);
        let dir = |dims: [usize; 4], seed| normal(dims, 0.0, 1.0, seed, &device);
        let (d_own, d_nb) = (dir([B, N, 3, 2 * C], 110), dir([B, N, 3, 2 * C], 111));
        let d_points = dir([B, N, 3, 1], 112).reshape([B, N, 3]);
        let d_mix = dir([1, 1, 3, 2 * C], 113).reshape([3, 2 * C]);
        // Small: every edge whose ⟨q, d⟩ changes sign inside ±h bends the secant (at 1e-2 the
        // split case was 7% off, at 1e-3 1%, at 1e-4 0.04%); f32 rounding stays far below.
        let h = 1e-4;
        let loss_split = |s: f64| {
            let own = x.own.clone() + d_own.clone().mul_scalar(s);
            let nb = x.neighbour.clone() + d_nb.clone().mul_scalar(s);
            let out = fused_split(&own, &nb, &g).expect("flex");
            (out * x.weights.clone()).sum().into_scalar::<f32>() as f64
        };
        let loss_points = |s: f64| {
            let p = x.points.clone() + d_points.clone().mul_scalar(s);
            let m = x.mix.clone() + d_mix.clone().mul_scalar(s);
            let out = fused_points(&p, &m, &g).expect("flex");
            (out * x.weights.clone()).sum().into_scalar::<f32>() as f64
        };
        let fd_split = (loss_split(h) - loss_split(-h)) / (2.0 * h);
        let fd_points = (loss_points(h) - loss_points(-h)) / (2.0 * h);

        let grads = gradients(true);
        let dot = |g: &Tensor<2>, d: Tensor<2>| (g.clone() * d).sum().into_scalar::<f32>() as f64;
        let analytic_split = dot(&grads[0], d_own.reshape([B * N, 6 * C]))
            + dot(&grads[1], d_nb.reshape([B * N, 6 * C]));
        let analytic_points = dot(&grads[2], d_points.reshape([B * N, 3])) + dot(&grads[3], d_mix);
        for (fd, an) in [(fd_split, analytic_split), (fd_points, analytic_points)] {
            assert!(an.abs() > 1.0, "a non-trivial derivative: {an}");
            assert!(
                (fd - an).abs() < 5e-3 * an.abs(),
                "finite difference {fd}, backward {an}"
            );
        }
    }
}
