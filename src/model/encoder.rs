//! The encoder q(z|Y): PointNet++ single-scale grouping over the joint demo cloud
//! `Y = Y_A ∪ Y_B` (centred on its joint mean), one logit per point, and separate softmaxes over
//! the action and the anchor points. Sampling, grouping and interpolation indices are computed
//! on the host (no gradient flows through point positions here).

use super::config::ModelConfig;
use super::layers::{float_tensor, index_tensor, to_host_ref, ConvStack, Mlp};
use crate::geometry::farthest_point::farthest_point_indices_flat;
use burn::prelude::*;

/// Scale a reference channel count by `encoder_width / 64` (at least 4).
fn scaled(c: usize, base: usize) -> usize {
    (c * base / 64).max(4)
}

/// The encoder's channel lists: PointNet++ SSG's reference ones scaled by
/// `encoder_width / 64` (each at least 4). Each list is a shared MLP's output widths, in order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EncoderChannels {
    /// Set abstraction 1's MLP, on the grouped points' relative xyz.
    pub sa1: [usize; 3],
    /// Set abstraction 2's MLP, on `[rel_xyz, sa1]`.
    pub sa2: [usize; 3],
    /// The global MLP, on `[xyz, sa2]` of set abstraction 2's centroids.
    pub global: [usize; 3],
    /// Feature propagation of the global feature to set abstraction 2's centroids.
    pub fp_global: [usize; 2],
    /// Feature propagation to set abstraction 1's centroids.
    pub fp2: [usize; 2],
    /// Feature propagation to every point.
    pub fp1: [usize; 3],
    /// The per-point logit head's hidden widths (its output is 1).
    pub head_hidden: [usize; 2],
}

impl EncoderChannels {
    /// The lists for `config.encoder_width`.
    pub fn new(config: &ModelConfig) -> Self {
        let c = |v: usize| scaled(v, config.encoder_width);
        Self {
            sa1: [c(64), c(64), c(128)],
            sa2: [c(128), c(128), c(256)],
            global: [c(256), c(512), c(1024)],
            fp_global: [c(256), c(256)],
            fp2: [c(256), c(128)],
            fp1: [c(128), c(128), c(128)],
            head_hidden: [c(128), c(128)],
        }
    }
}

/// One set-abstraction level: FPS centroids, ball grouping, a shared MLP, max over the ball.
#[derive(Module, Debug)]
pub struct SetAbstraction {
    /// MLP on `[rel_xyz, features]`.
    pub mlp: ConvStack,
    /// Fraction of points kept as centroids.
    pub ratio: f64,
    /// Ball radius, metres.
    pub radius_m: f64,
    /// Points per ball.
    pub neighbours: usize,
}

/// Ball query on the host: for each centroid, the first `s` points within `radius` (in index
/// order), padded with the first found (the centroid itself is always within). Flat indices.
fn ball_query(
    xyz: &[f32],
    b: usize,
    n: usize,
    centres: &[usize],
    m: usize,
    radius: f64,
    s: usize,
) -> Vec<usize> {
    let r2 = (radius * radius) as f32;
    let mut out = Vec::with_capacity(b * m * s);
    for bi in 0..b {
        for ci in 0..m {
            let c = centres[bi * m + ci];
            let cp = &xyz[c * 3..c * 3 + 3];
            let start = out.len();
            for j in 0..n {
                let g = bi * n + j;
                let p = &xyz[g * 3..g * 3 + 3];
                let d = (p[0] - cp[0]).powi(2) + (p[1] - cp[1]).powi(2) + (p[2] - cp[2]).powi(2);
                if d <= r2 {
                    out.push(g);
                    if out.len() - start == s {
                        break;
                    }
                }
            }
            let first = if out.len() > start { out[start] } else { c };
            if out.len() == start {
                out.push(c);
            }
            while out.len() - start < s {
                out.push(first);
            }
        }
    }
    out
}

impl SetAbstraction {
    fn new(
        c_in: usize,
        channels: &[usize],
        ratio: f64,
        radius_m: f64,
        neighbours: usize,
        device: &Device,
    ) -> Self {
        Self {
            mlp: ConvStack::new(c_in + 3, channels, device),
            ratio,
            radius_m,
            neighbours,
        }
    }

    /// `xyz`: `[B, N, 3]`, `features`: `[B, N, C]` or none → centroids `[B, M, 3]` and their
    /// features `[B, M, C']`.
    fn forward(&self, xyz: Tensor<3>, features: Option<Tensor<3>>) -> (Tensor<3>, Tensor<3>) {
        let [b, n, _] = xyz.dims();
        let dev = xyz.device();
        let m = ((n as f64 * self.ratio).round() as usize).clamp(1, n);
        let s = self.neighbours.min(n);
        let host = to_host_ref(&xyz);
        let mut centres = Vec::with_capacity(b * m);
        for bi in 0..b {
            let local = farthest_point_indices_flat(&host[bi * n * 3..(bi + 1) * n * 3], m);
            centres.extend(local.into_iter().map(|j| bi * n + j));
        }
        let groups = ball_query(&host, b, n, &centres, m, self.radius_m, s);
        let flat_xyz = xyz.reshape([b * n, 3]);
        let new_xyz = flat_xyz
            .clone()
            .select(0, index_tensor(&centres, &dev))
            .reshape([b, m, 3]);
        let gidx = index_tensor(&groups, &dev);
        let rel = flat_xyz.select(0, gidx.clone()).reshape([b, m, s, 3])
            - new_xyz.clone().unsqueeze_dim::<4>(2);
        let grouped = match features {
            Some(f) => {
                let c = f.dims()[2];
                let gf = f.reshape([b * n, c]).select(0, gidx).reshape([b, m, s, c]);
                Tensor::cat(vec![rel, gf], 3)
            }
            None => rel,
        };
        let h = self.mlp.forward(grouped);
        let c = h.dims()[3];
        (new_xyz, h.max_dim(2).reshape([b, m, c]))
    }
}

/// Feature propagation: inverse-distance interpolation from the `k` nearest coarse points,
/// concatenated with the skip features, then a shared MLP.
#[derive(Module, Debug)]
pub struct FeaturePropagation {
    /// MLP on `[interpolated, skip]`.
    pub mlp: ConvStack,
    /// Interpolation neighbours (1 or 3).
    pub k: usize,
}

impl FeaturePropagation {
    /// `dense`: `[B, N, 3]` target positions, `coarse`: `[B, S, 3]` with features `[B, S, C]`,
    /// `skip`: `[B, N, C_s]` → `[B, N, C']`.
    fn forward(
        &self,
        dense: &Tensor<3>,
        coarse: &Tensor<3>,
        coarse_feat: Tensor<3>,
        skip: Option<Tensor<3>>,
    ) -> Tensor<3> {
        let [b, n, _] = dense.dims();
        let [_, s, c] = coarse_feat.dims();
        let dev = dense.device();
        let k = self.k.min(s);
        let interp = if s == 1 {
            coarse_feat.expand([b, n, c])
        } else {
            let dh = to_host_ref(dense);
            let ch = to_host_ref(coarse);
            let mut idx = Vec::with_capacity(b * n * k);
            let mut w = Vec::with_capacity(b * n * k);
            let mut d = vec![(0.0f32, 0usize); s];
            for bi in 0..b {
                for i in 0..n {
                    let p = &dh[(bi * n + i) * 3..(bi * n + i) * 3 + 3];
                    for (j, dj) in d.iter_mut().enumerate() {
                        let q = &ch[(bi * s + j) * 3..(bi * s + j) * 3 + 3];
                        *dj = (
                            (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2),
                            j,
                        );
                    }
                    d.select_nth_unstable_by(k - 1, |x, y| x.0.total_cmp(&y.0));
                    let inv: Vec<f32> = d[..k]
                        .iter()
                        .map(|(dd, _)| 1.0 / (dd.sqrt() + 1e-8))
                        .collect();
                    let total: f32 = inv.iter().sum();
                    for (t, (_, j)) in d[..k].iter().enumerate() {
                        idx.push(bi * s + j);
                        w.push(inv[t] / total);
                    }
                }
            }
            let g = coarse_feat
                .reshape([b * s, c])
                .select(0, index_tensor(&idx, &dev))
                .reshape([b, n, k, c]);
            let wt = float_tensor(w, [b, n, k, 1], &dev);
            (g * wt).sum_dim(2).reshape([b, n, c])
        };
        let x = match skip {
            Some(sk) => Tensor::cat(vec![interp, sk], 2),
            None => interp,
        };
        self.mlp.forward(x)
    }
}

/// q(z|Y): PointNet++ SSG segmentation network with one output per point.
#[derive(Module, Debug)]
pub struct Encoder {
    sa1: SetAbstraction,
    sa2: SetAbstraction,
    global: ConvStack,
    fp_global: FeaturePropagation,
    fp2: FeaturePropagation,
    fp1: FeaturePropagation,
    head: Mlp,
}

impl Encoder {
    /// The encoder with the channel lists of [`EncoderChannels`].
    pub fn new(config: &ModelConfig, device: &Device) -> Self {
        let EncoderChannels {
            sa1,
            sa2,
            global: gl,
            fp_global: f3,
            fp2: f2,
            fp1: f1,
            head_hidden,
        } = EncoderChannels::new(config);
        Self {
            sa1: SetAbstraction::new(
                0,
                &sa1,
                config.sa1_ratio,
                config.sa1_radius_m,
                config.ball_neighbours,
                device,
            ),
            sa2: SetAbstraction::new(
                sa1[2],
                &sa2,
                config.sa2_ratio,
                config.sa2_radius_m,
                config.ball_neighbours,
                device,
            ),
            global: ConvStack::new(sa2[2] + 3, &gl, device),
            fp_global: FeaturePropagation {
                mlp: ConvStack::new(gl[2] + sa2[2], &f3, device),
                k: 1,
            },
            fp2: FeaturePropagation {
                mlp: ConvStack::new(f3[1] + sa1[2], &f2, device),
                k: 3,
            },
            fp1: FeaturePropagation {
                mlp: ConvStack::new(f2[1], &f1, device),
                k: 3,
            },
            head: Mlp::new(f1[2], &head_hidden, 1, device),
        }
    }

    /// `action`: `[B, N, 3]`, `anchor`: `[B, M, 3]` demo clouds (any common frame) → logits of
    /// q(z_A|Y) `[B, N]` and of q(z_B|Y) `[B, M]` (softmax each over its own points).
    pub fn forward(&self, action: Tensor<3>, anchor: Tensor<3>) -> (Tensor<2>, Tensor<2>) {
        let [b, n, _] = action.dims();
        let m = anchor.dims()[1];
        let joint = Tensor::cat(vec![action, anchor], 1);
        let joint = joint.clone() - joint.mean_dim(1);
        let (xyz1, f1) = self.sa1.forward(joint.clone(), None);
        let (xyz2, f2) = self.sa2.forward(xyz1.clone(), Some(f1.clone()));
        let g = self
            .global
            .forward(Tensor::cat(vec![xyz2.clone(), f2.clone()], 2));
        let cg = g.dims()[2];
        let g = g.max_dim(1).reshape([b, 1, cg]);
        let zero = Tensor::<3>::zeros([b, 1, 3], &joint.device());
        let u2 = self.fp_global.forward(&xyz2, &zero, g, Some(f2));
        let u1 = self.fp2.forward(&xyz1, &xyz2, u2, Some(f1));
        let u0 = self.fp1.forward(&joint, &xyz1, u1, None);
        let logits = self.head.forward(u0).reshape([b, n + m]);
        (logits.clone().narrow(1, 0, n), logits.narrow(1, n, m))
    }
}
