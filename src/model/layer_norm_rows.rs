//! The reference implementation's LayerNorm (`γ (x − mean) / (std + 1e-6) + β` over the last
//! dimension, unbiased std) as one pass per row with a hand-written backward.
//!
//! Composed from burn's ops it is a variance-and-mean, a square root, a subtraction, a
//! division, a product and a sum, each with its own output and backward pass; the cross
//! transformers of a training step run ten of them on `[B, L, W]`. Here the forward reads each
//! row twice and writes it once, and keeps each row's mean and `std + 1e-6`; the backward is
//! `dx = (dy − mean(dy)) / s − (x − μ) Σ(dy (x − μ)) / (s² (C − 1) σ)` with `dy = γ ⊙ grad`, and
//! `dγ`, `dβ` are summed over the rows in a fixed order (so a step is the same for any thread
//! count). On Flex (with or without autodiff) the kernel runs; elsewhere the composed ops do.
//! Tested against them in value and gradient.

use super::lanes::{lane_dot_shifted, lane_sum, lane_sum_of, with_avx2};
use super::layers::{flex_tensor, flex_values};
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::prelude::*;
use rayon::prelude::*;
use std::sync::Arc;

/// Added to the standard deviation (the reference's 1e-6).
const STD_EPS: f32 = 1e-6;

/// Rows per parallel task, and per partial sum of dγ and dβ (fixed, so the sums' order is).
const ROWS_PER_TASK: usize = 64;

/// `x` `[B, L, C]`, `gamma`, `beta` `[C]` → `γ (x − mean) / (std + 1e-6) + β` per row.
pub fn layer_norm_rows(x: Tensor<3>, gamma: Tensor<1>, beta: Tensor<1>) -> Tensor<3> {
    fused(&x, &gamma, &beta).unwrap_or_else(|| composed(x, gamma, beta))
}

/// The composed reference, from burn's ops (any backend).
pub fn composed(x: Tensor<3>, gamma: Tensor<1>, beta: Tensor<1>) -> Tensor<3> {
    let (var, mean) = x.clone().var_mean(2);
    let std = var.sqrt().add_scalar(STD_EPS as f64);
    let y = (x - mean) / std;
    y * gamma.unsqueeze_dims::<3>(&[0, 1]) + beta.unsqueeze_dims::<3>(&[0, 1])
}

fn fused(x: &Tensor<3>, gamma: &Tensor<1>, beta: &Tensor<1>) -> Option<Tensor<3>> {
    let c = x.dims()[2];
    if c < 2 || gamma.dims()[0] != c || beta.dims()[0] != c {
        return None;
    }
    if let (Ok(px), Ok(pg), Ok(pb)) = (
        x.clone().try_into_primitive::<Autodiff<Flex>>(),
        gamma.clone().try_into_primitive::<Autodiff<Flex>>(),
        beta.clone().try_into_primitive::<Autodiff<Flex>>(),
    ) {
        let (out, stats) = forward(px.primitive(), pg.primitive(), pb.primitive());
        let result = match LayerNormBackward
            .prepare::<NoCheckpointing>([px.node(), pg.node(), pb.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish(
                (
                    px.primitive().clone(),
                    pg.primitive().clone(),
                    Arc::new(stats),
                ),
                out,
            ),
            OpsKind::UnTracked(prep) => prep.finish(out),
        };
        return Some(Tensor::from_primitive::<Autodiff<Flex>>(result));
    }
    if let (Ok(px), Ok(pg), Ok(pb)) = (
        x.clone().try_into_primitive::<Flex>(),
        gamma.clone().try_into_primitive::<Flex>(),
        beta.clone().try_into_primitive::<Flex>(),
    ) {
        return Some(Tensor::from_primitive::<Flex>(forward(&px, &pg, &pb).0));
    }
    None
}

/// Per row: the mean μ and s = σ + 1e-6 (σ the unbiased standard deviation).
type RowStats = Vec<(f32, f32)>;

/// A block of rows' partial sums of dγ and dβ, `[C]` each.
type Partial = (Vec<f32>, Vec<f32>);

/// One row's mean and unbiased standard deviation.
#[inline(always)]
fn mean_std(r: &[f32]) -> (f32, f32) {
    let c = r.len() as f32;
    let mean = lane_sum(r) / c;
    let ss = lane_sum_of(r, |v| (v - mean) * (v - mean));
    (mean, (ss / (c - 1.0)).sqrt())
}

with_avx2! {
fn forward(x: &FlexTensor, gamma: &FlexTensor, beta: &FlexTensor) -> (FlexTensor, RowStats) {
    let xs = flex_values(x);
    let (g, b) = (flex_values(gamma), flex_values(beta));
    let c = g.len();
    let mut out = vec![0.0f32; xs.len()];
    let mut stats: RowStats = vec![(0.0, 0.0); xs.len() / c];
    out.par_chunks_mut(c)
        .zip(xs.par_chunks(c))
        .zip(stats.par_iter_mut())
        .with_min_len(ROWS_PER_TASK)
        .for_each(|((o, r), st)| {
            let (mean, std) = mean_std(r);
            let s = std + STD_EPS;
            for (((oi, &xi), &gi), &bi) in o.iter_mut().zip(r).zip(g.iter()).zip(b.iter()) {
                *oi = (xi - mean) / s * gi + bi;
            }
            *st = (mean, s);
        });
    (flex_tensor(out, x.layout().shape().clone()), stats)
}
}

#[derive(Debug)]
struct LayerNormBackward;

impl Backward<Flex, 3> for LayerNormBackward {
    /// The input x, γ, and each row's (μ, s).
    type State = (FlexTensor, FlexTensor, Arc<RowStats>);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad = grads.consume::<Flex>(&ops.node);
        let [node_x, node_gamma, node_beta] = ops.parents;
        let (x, gamma, stats) = ops.state;
        let (xs, gs, gam) = (flex_values(&x), flex_values(&grad), flex_values(&gamma));
        let c = gam.len();
        // dγ and dβ: partial sums over fixed blocks of rows, added in block order.
        let partials = gamma_beta_partials(&xs, &gs, &stats, c);
        if let Some(node) = node_x {
            let dx = input_gradient(&xs, &gs, &gam, &stats);
            grads.register::<Flex>(node.id, flex_tensor(dx, x.layout().shape().clone()));
        }
        let sum_blocks = |pick: fn(&Partial) -> &Vec<f32>| {
            let mut total = vec![0.0f32; c];
            for p in &partials {
                for (t, v) in total.iter_mut().zip(pick(p)) {
                    *t += v;
                }
            }
            flex_tensor(total, Shape::new([c]))
        };
        if let Some(node) = node_gamma {
            grads.register::<Flex>(node.id, sum_blocks(|p| &p.0));
        }
        if let Some(node) = node_beta {
            grads.register::<Flex>(node.id, sum_blocks(|p| &p.1));
        }
    }
}

with_avx2! {
/// Per fixed block of [`ROWS_PER_TASK`] rows, the partial sums of dγ and dβ (`[C]` each).
fn gamma_beta_partials(xs: &[f32], gs: &[f32], stats: &RowStats, c: usize) -> Vec<Partial> {
    xs
        .par_chunks(c * ROWS_PER_TASK)
        .zip(gs.par_chunks(c * ROWS_PER_TASK))
        .zip(stats.par_chunks(ROWS_PER_TASK))
        .map(|((xb, gb), sb)| {
            let (mut dg, mut db) = (vec![0.0f32; c], vec![0.0f32; c]);
            for ((r, gr), &(mean, s)) in xb.chunks(c).zip(gb.chunks(c)).zip(sb) {
                for j in 0..c {
                    dg[j] += gr[j] * (r[j] - mean) / s;
                    db[j] += gr[j];
                }
            }
            (dg, db)
        })
        .collect()
}
}

with_avx2! {
/// dx of the rows `xs` (`[R, C]`) for the output gradient `gs`, γ `gam` and the rows' (μ, s).
fn input_gradient(xs: &[f32], gs: &[f32], gam: &[f32], stats: &RowStats) -> Vec<f32> {
    let c = gam.len();
    let cf = c as f32;
    let mut dx = vec![0.0f32; xs.len()];
    dx.par_chunks_mut(c)
        .zip(xs.par_chunks(c).zip(gs.par_chunks(c)))
        .zip(stats.par_iter())
        .with_min_len(ROWS_PER_TASK)
        .for_each(|((d, (r, gr)), &(mean, s))| {
            let sigma = s - STD_EPS;
            // Σ dy and Σ dy (x − μ), with dy = grad ⊙ γ.
            let (dy_sum, dy_dev) = lane_dot_shifted(gr, gam, r, mean);
            let dy_mean = dy_sum / cf;
            // A constant row has σ = 0: its spread term is taken as zero.
            let spread = if sigma > 0.0 {
                dy_dev / (s * s * (cf - 1.0) * sigma)
            } else {
                0.0
            };
            for j in 0..c {
                d[j] = (gr[j] * gam[j] - dy_mean) / s - (r[j] - mean) * spread;
            }
        });
    dx
}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::layers::to_host;
    use crate::model::test_tensors::{max_abs_diff, normal};

    #[test]
    fn the_kernel_matches_the_composed_layer_norm_in_value_and_gradient() {
        let device = Device::flex().autodiff();
        // 2·70 rows: more than one block of the dγ, dβ sums.
        let x = normal([2, 70, 12], 0.5, 2.0, 1, &device);
        let gamma = normal([12], 1.0, 0.3, 2, &device);
        let beta = normal([12], 0.0, 0.3, 3, &device);
        let w = normal([2, 70, 12], 0.0, 1.0, 4, &device);
        let run = |ours: bool| {
            let (x, g, b) = (
                x.clone().require_grad(),
                gamma.clone().require_grad(),
                beta.clone().require_grad(),
            );
            let y = if ours {
                fused(&x, &g, &b).expect("autodiff flex")
            } else {
                composed(x.clone(), g.clone(), b.clone())
            };
            let grads = (y.clone() * w.clone()).sum().backward();
            (
                y.inner(),
                x.grad(&grads).expect("dx"),
                g.grad(&grads).expect("dγ"),
                b.grad(&grads).expect("dβ"),
            )
        };
        let (y, dx, dg, db) = run(true);
        let (y_ref, dx_ref, dg_ref, db_ref) = run(false);
        assert!(max_abs_diff(y, y_ref) < 1e-5);
        assert!(to_host(dx.clone()).iter().any(|v| v.abs() > 1e-2));
        assert!(max_abs_diff(dx, dx_ref) < 1e-5);
        assert!(max_abs_diff(dg, dg_ref) < 1e-4);
        assert!(max_abs_diff(db, db_ref) < 1e-4);
        // Without autodiff the kernel runs, with the same values.
        let plain = normal([3, 5, 8], 0.0, 1.0, 5, &Device::flex());
        let (g, b) = (
            normal([8], 1.0, 0.3, 6, &Device::flex()),
            normal([8], 0.0, 0.3, 7, &Device::flex()),
        );
        let ours = layer_norm_rows(plain.clone(), g.clone(), b.clone());
        assert!(max_abs_diff(ours, composed(plain, g, b)) < 1e-5);
    }

    #[test]
    fn the_avx2_and_the_baseline_copies_give_the_same_bits() {
        let run = || {
            let device = Device::flex().autodiff();
            let x = normal([2, 70, 12], 0.5, 2.0, 1, &device).require_grad();
            let g = normal([12], 1.0, 0.3, 2, &device).require_grad();
            let b = normal([12], 0.0, 0.3, 3, &device).require_grad();
            let w = normal([2, 70, 12], 0.0, 1.0, 4, &device);
            let y = fused(&x, &g, &b).expect("autodiff flex");
            let grads = (y.clone() * w).sum().backward();
            let mut values = vec![to_host(y.inner())];
            values.push(to_host(x.grad(&grads).expect("dx")));
            values.push(to_host(g.grad(&grads).expect("dγ")));
            values.push(to_host(b.grad(&grads).expect("dβ")));
            values
        };
        match crate::model::lanes::both_copies(run) {
            Some((wide, base)) => assert_eq!(wide, base),
            None => eprintln!("no AVX2 on this CPU: one copy only, nothing to compare"),
        }
    }

    #[test]
    fn the_input_gradient_matches_finite_differences() {
        let device = Device::flex().autodiff();
        let x = normal([1, 3, 6], 0.0, 1.0, 8, &device).require_grad();
        let gamma = normal([6], 1.0, 0.3, 9, &device);
        let beta = normal([6], 0.0, 0.3, 10, &device);
        let w = normal([1, 3, 6], 0.0, 1.0, 11, &device);
        let grads = (layer_norm_rows(x.clone(), gamma.clone(), beta.clone()) * w.clone())
            .sum()
            .backward();
        let g = to_host(x.grad(&grads).expect("dx"));
        let base = to_host(x.clone().inner());
        let (gh, bh, wh) = (
            to_host(gamma.inner()),
            to_host(beta.inner()),
            to_host(w.inner()),
        );
        let loss = |v: &[f32]| -> f64 {
            v.chunks(6)
                .zip(wh.chunks(6))
                .map(|(r, wr)| {
                    let (mean, std) = mean_std(r);
                    let s = std + STD_EPS;
                    (0..6)
                        .map(|j| (((r[j] - mean) / s * gh[j] + bh[j]) * wr[j]) as f64)
                        .sum::<f64>()
                })
                .sum()
        };
        let h = 1e-3f32;
        for i in 0..base.len() {
            let (mut up, mut down) = (base.clone(), base.clone());
            up[i] += h;
            down[i] -= h;
            let numeric = (loss(&up) - loss(&down)) / (2.0 * h as f64);
            assert!(
                (numeric - g[i] as f64).abs() < 1e-2,
                "entry {i}: {numeric} vs {}",
                g[i]
            );
        }
    }
}
