//! The core of multi-head attention, `P_h = softmax(Q_h K_hᵀ / √d)` and `C_h = P_h V_h` per
//! head h, as two fused kernels with hand-written backwards, on the projections' own layout
//! `[B, L, W]` (head h is columns `h·d .. (h+1)·d`, `d = W / heads`): no head split or merge is
//! copied.
//!
//! Composed from burn's ops (split views, a batched product, a scalar division, the fused
//! softmax, a second product, a merge copy) the core of each attention was about 4× the time of
//! its multiply-adds at the gemm's speed in a training step (`perf` and timers, session 25):
//! each op allocates and passes over a `[B, heads, L_q, L_k]` tensor, and the autodiff graph
//! holds a node per op. Here, per (batch, head): one gemm writes the scores already scaled by
//! 1/√d (gemm's product factor), the softmax runs on that block while it is in cache
//! ([`super::lanes`]), and one gemm writes the context straight into its columns of
//! `[B, L_q, W]`. The backwards are the same few products: `dS = P ⊙ (dP − Σ_row dP ⊙ P)`,
//! `dQ_h = dS K_h / √d`, `dK_h = dSᵀ Q_h / √d`; `dP_h = dC_h V_hᵀ`, `dV_h = P_hᵀ dC_h`.
//! Measured: the stage-2 training step of `cpu-equi` 12% faster on one core (session 25).
//!
//! The (batch, head) blocks are independent and each runs single-threaded gemm, so the values do
//! not depend on the number of threads. On Flex (with or without autodiff, no checkpointing)
//! the kernels run; elsewhere [`probabilities`] and [`context`] answer `None` and the caller
//! composes burn's ops. Tested against the composed ops (values to 1e-5, gradients) and by
//! finite differences.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::autodiff::NodeId;
use burn::backend::flex::FlexTensor;
use burn::backend::Flex;
use burn::prelude::*;
use rayon::prelude::*;

use super::lanes::{softmax_backward_rows, softmax_rows};
use super::layers::{flex_op2, flex_tensor, flex_values};

/// Attention weights of `q` `[B, L_q, W]` over `k` `[B, L_k, W]` with `heads` heads (W a
/// multiple of `heads`): `[B, heads, L_q, L_k]`, each row softmax(q_h · k_h / √d) (rows sum to
/// 1). `None` off Flex, or where the shapes do not fit.
pub fn probabilities(q: &Tensor<3>, k: &Tensor<3>, heads: usize) -> Option<Tensor<4>> {
    let ([b, _, w], [bk, _, wk]) = (q.dims(), k.dims());
    if heads == 0 || w % heads != 0 || b != bk || w != wk {
        return None;
    }
    flex_op2(q, k, ProbabilitiesBackward, |q, k| {
        let p = probabilities_forward(&q, &k, heads);
        (p.clone(), (q, k, p))
    })
}

/// The heads' contexts `C_h = P_h V_h` of `p` `[B, heads, L_q, L_k]` (from [`probabilities`])
/// and `v` `[B, L_k, W]`, merged: `[B, L_q, W]`, head h in columns `h·d .. (h+1)·d`. `None`
/// off Flex, or where the shapes do not fit.
pub fn context(p: &Tensor<4>, v: &Tensor<3>) -> Option<Tensor<3>> {
    let ([b, heads, _, lk], [bv, lv, w]) = (p.dims(), v.dims());
    if heads == 0 || w % heads != 0 || b != bv || lk != lv {
        return None;
    }
    flex_op2(p, v, ContextBackward, |p, v| {
        (context_forward(&p, &v), (p, v))
    })
}

/// A `[B, L, W]` operand as gemm reads one head of it: storage, start, and strides.
struct Rows<'a> {
    data: &'a [f32],
    start: isize,
    strides: [isize; 3],
}

impl<'a> Rows<'a> {
    fn of(t: &'a FlexTensor) -> Self {
        let s = t.layout().strides();
        Self {
            data: t.storage::<f32>(),
            start: t.layout().start_offset() as isize,
            strides: [s[0], s[1], s[2]],
        }
    }

    /// Pointer to element (batch `b`, row 0, column `col`).
    fn at(&self, b: usize, col: usize) -> *const f32 {
        self.data.as_ptr().wrapping_offset(
            self.start + b as isize * self.strides[0] + col as isize * self.strides[2],
        )
    }

    /// (row stride, column stride) of one batch's `[L, W]` matrix.
    fn row_col(&self) -> (isize, isize) {
        (self.strides[1], self.strides[2])
    }
}

/// A raw output buffer shared by the (batch, head) tasks, each writing its own elements.
#[derive(Clone, Copy)]
struct Out(*mut f32);
// SAFETY: the tasks write disjoint elements (their own head's columns or their own block), and
// the buffer outlives the parallel loop that uses it.
unsafe impl Send for Out {}
unsafe impl Sync for Out {}

impl Out {
    fn at(self, offset: usize) -> *mut f32 {
        self.0.wrapping_add(offset)
    }
}

/// `dst` `[m, n]` (row stride `dst_rs`, column stride 1) = `factor` · `lhs` `[m, k]` × `rhs`
/// `[k, n]`, at the given (row, column) strides; single-threaded.
///
/// # Safety
/// `dst` must address `m` rows of `n` writable elements at row stride `dst_rs`, and `lhs` and
/// `rhs` readable matrices at their strides.
#[allow(clippy::too_many_arguments)]
unsafe fn product(
    (m, n, k): (usize, usize, usize),
    dst: *mut f32,
    dst_rs: isize,
    lhs: *const f32,
    (lhs_rs, lhs_cs): (isize, isize),
    rhs: *const f32,
    (rhs_rs, rhs_cs): (isize, isize),
    factor: f32,
) {
    // SAFETY: as this function's contract; `read_dst` false, so `dst` is only written.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            dst_rs,
            false,
            lhs,
            lhs_cs,
            lhs_rs,
            rhs,
            rhs_cs,
            rhs_rs,
            0.0f32,
            factor,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// Registers `values` (shaped like `like`) as the gradient of node `id`, where both are there.
fn register(
    grads: &mut Gradients,
    id: Option<NodeId>,
    values: Option<Vec<f32>>,
    like: &FlexTensor,
) {
    if let (Some(id), Some(values)) = (id, values) {
        grads.register::<Flex>(id, flex_tensor(values, like.layout().shape().clone()));
    }
}

/// A vector of `len` elements that the caller writes in full before reading.
fn uninit(len: usize) -> Vec<f32> {
    let mut v = Vec::with_capacity(len);
    // SAFETY: f32 has no invalid bit patterns, and every caller writes all `len` elements (each
    // (batch, head) task its block or columns, together covering the whole) before any read.
    #[allow(clippy::uninit_vec)]
    unsafe {
        v.set_len(len)
    };
    v
}

/// 1/√d, the scores' scale, as gemm applies it to each product.
fn inverse_sqrt(d: usize) -> f32 {
    (1.0 / (d as f64).sqrt()) as f32
}

fn probabilities_forward(q: &FlexTensor, k: &FlexTensor, heads: usize) -> FlexTensor {
    let (qs, ks) = (q.layout().shape(), k.layout().shape());
    let (b, lq, w, lk) = (qs[0], qs[1], qs[2], ks[1]);
    let d = w / heads;
    let block = lq * lk;
    let mut out = uninit(b * heads * block);
    if block > 0 && d > 0 {
        let (qv, kv) = (Rows::of(q), Rows::of(k));
        let scale = inverse_sqrt(d);
        out.par_chunks_mut(block)
            .enumerate()
            .for_each(|(unit, scores)| {
                let (bi, h) = (unit / heads, unit % heads);
                let (q_rs, q_cs) = qv.row_col();
                let (k_rs, k_cs) = kv.row_col();
                // SAFETY: `scores` is this unit's lq × lk block; q's and k's head columns
                // are within their storage at their strides.
                unsafe {
                    product(
                        (lq, lk, d),
                        scores.as_mut_ptr(),
                        lk as isize,
                        qv.at(bi, h * d),
                        (q_rs, q_cs),
                        kv.at(bi, h * d),
                        (k_cs, k_rs),
                        scale,
                    );
                }
                softmax_rows(scores, lk);
            });
    } else {
        out.fill(0.0);
    }
    flex_tensor(out, Shape::from(vec![b, heads, lq, lk]))
}

#[derive(Debug)]
struct ProbabilitiesBackward;

impl Backward<Flex, 2> for ProbabilitiesBackward {
    /// Q `[B, L_q, W]`, K `[B, L_k, W]` and the output P `[B, heads, L_q, L_k]`.
    type State = (FlexTensor, FlexTensor, FlexTensor);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad = grads.consume::<Flex>(&ops.node);
        let [node_q, node_k] = ops.parents;
        if node_q.is_none() && node_k.is_none() {
            return;
        }
        let (q, k, p) = ops.state;
        let ps = p.layout().shape();
        let (b, heads, lq, lk) = (ps[0], ps[1], ps[2], ps[3]);
        let w = q.layout().shape()[2];
        let d = w / heads;
        let block = lq * lk;
        let (pv, gv) = (flex_values(&p), flex_values(&grad));
        let (qv, kv) = (Rows::of(&q), Rows::of(&k));
        let (q_rs, q_cs) = qv.row_col();
        let (k_rs, k_cs) = kv.row_col();
        let scale = inverse_sqrt(d);
        let mut dq = node_q.as_ref().map(|_| uninit(b * lq * w));
        let mut dk = node_k.as_ref().map(|_| uninit(b * lk * w));
        let dq_out = dq.as_mut().map(|v| Out(v.as_mut_ptr()));
        let dk_out = dk.as_mut().map(|v| Out(v.as_mut_ptr()));
        if block > 0 && d > 0 {
            (0..b * heads).into_par_iter().for_each_init(
                || vec![0.0f32; block],
                |ds, unit| {
                    let (bi, h) = (unit / heads, unit % heads);
                    let span = unit * block..(unit + 1) * block;
                    softmax_backward_rows(ds, &pv[span.clone()], &gv[span], lk);
                    // SAFETY: each unit writes its own head's columns of batch `bi` of dQ
                    // (lq rows) and dK (lk rows), at row stride w; `ds` is lq × lk.
                    unsafe {
                        if let Some(out) = dq_out {
                            product(
                                (lq, d, lk),
                                out.at(bi * lq * w + h * d),
                                w as isize,
                                ds.as_ptr(),
                                (lk as isize, 1),
                                kv.at(bi, h * d),
                                (k_rs, k_cs),
                                scale,
                            );
                        }
                        if let Some(out) = dk_out {
                            product(
                                (lk, d, lq),
                                out.at(bi * lk * w + h * d),
                                w as isize,
                                ds.as_ptr(),
                                (1, lk as isize),
                                qv.at(bi, h * d),
                                (q_rs, q_cs),
                                scale,
                            );
                        }
                    }
                },
            );
        } else {
            dq.iter_mut().chain(dk.iter_mut()).for_each(|v| v.fill(0.0));
        }
        register(grads, node_q.map(|n| n.id), dq, &q);
        register(grads, node_k.map(|n| n.id), dk, &k);
    }
}

fn context_forward(p: &FlexTensor, v: &FlexTensor) -> FlexTensor {
    let ps = p.layout().shape();
    let (b, heads, lq, lk) = (ps[0], ps[1], ps[2], ps[3]);
    let w = v.layout().shape()[2];
    let d = w / heads;
    let mut out = uninit(b * lq * w);
    if lk > 0 && lq > 0 && d > 0 {
        let pv = flex_values(p);
        let vv = Rows::of(v);
        let (v_rs, v_cs) = vv.row_col();
        let dst = Out(out.as_mut_ptr());
        (0..b * heads).into_par_iter().for_each(|unit| {
            let (bi, h) = (unit / heads, unit % heads);
            // SAFETY: the unit writes its head's columns of batch `bi` (lq rows, row stride
            // w); P's block and v's head columns are within their storage.
            unsafe {
                product(
                    (lq, d, lk),
                    dst.at(bi * lq * w + h * d),
                    w as isize,
                    pv.as_ptr().wrapping_add(unit * lq * lk),
                    (lk as isize, 1),
                    vv.at(bi, h * d),
                    (v_rs, v_cs),
                    1.0,
                );
            }
        });
    } else {
        out.fill(0.0);
    }
    flex_tensor(out, Shape::from(vec![b, lq, w]))
}

#[derive(Debug)]
struct ContextBackward;

impl Backward<Flex, 2> for ContextBackward {
    /// P `[B, heads, L_q, L_k]` and V `[B, L_k, W]`.
    type State = (FlexTensor, FlexTensor);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad = grads.consume::<Flex>(&ops.node);
        let [node_p, node_v] = ops.parents;
        if node_p.is_none() && node_v.is_none() {
            return;
        }
        let (p, v) = ops.state;
        let ps = p.layout().shape();
        let (b, heads, lq, lk) = (ps[0], ps[1], ps[2], ps[3]);
        let w = v.layout().shape()[2];
        let d = w / heads;
        let block = lq * lk;
        let pv = flex_values(&p);
        let (vv, gv) = (Rows::of(&v), Rows::of(&grad));
        let (v_rs, v_cs) = vv.row_col();
        let (g_rs, g_cs) = gv.row_col();
        let mut dp = node_p.as_ref().map(|_| uninit(b * heads * block));
        let mut dv = node_v.as_ref().map(|_| uninit(b * lk * w));
        let dp_out = dp.as_mut().map(|x| Out(x.as_mut_ptr()));
        let dv_out = dv.as_mut().map(|x| Out(x.as_mut_ptr()));
        if block > 0 && d > 0 {
            (0..b * heads).into_par_iter().for_each(|unit| {
                let (bi, h) = (unit / heads, unit % heads);
                // SAFETY: each unit writes its own lq × lk block of dP and its head's columns
                // of batch `bi` of dV (lk rows, row stride w).
                unsafe {
                    if let Some(out) = dp_out {
                        product(
                            (lq, lk, d),
                            out.at(unit * block),
                            lk as isize,
                            gv.at(bi, h * d),
                            (g_rs, g_cs),
                            vv.at(bi, h * d),
                            (v_cs, v_rs),
                            1.0,
                        );
                    }
                    if let Some(out) = dv_out {
                        product(
                            (lk, d, lq),
                            out.at(bi * lk * w + h * d),
                            w as isize,
                            pv.as_ptr().wrapping_add(unit * block),
                            (1, lk as isize),
                            gv.at(bi, h * d),
                            (g_rs, g_cs),
                            1.0,
                        );
                    }
                }
            });
        } else {
            dp.iter_mut().chain(dv.iter_mut()).for_each(|x| x.fill(0.0));
        }
        register(grads, node_p.map(|n| n.id), dp, &p);
        register(grads, node_v.map(|n| n.id), dv, &v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::layers::to_host;
    use crate::model::test_tensors::{max_abs_diff, normal};
    use burn::tensor::activation::softmax;

    const B: usize = 2;
    const H: usize = 3;
    const D: usize = 4;
    const W: usize = H * D;
    const LQ: usize = 5;
    const LK: usize = 7;

    /// The composed reference: split heads, scores, division, softmax, context, merge.
    fn reference(q: Tensor<3>, k: Tensor<3>, v: Tensor<3>) -> (Tensor<4>, Tensor<3>) {
        let split = |x: Tensor<3>| {
            let [b, l, w] = x.dims();
            x.reshape([b, l, H, w / H]).swap_dims(1, 2)
        };
        let (q, k, v) = (split(q), split(k), split(v));
        let scores = q.matmul(k.swap_dims(2, 3)).div_scalar((D as f64).sqrt());
        let p = softmax(scores, 3);
        let c = p.clone().matmul(v).swap_dims(1, 2).reshape([B, LQ, W]);
        (p, c)
    }

    struct Inputs {
        q: Tensor<3>,
        k: Tensor<3>,
        v: Tensor<3>,
        /// Weights of Σ w_c · C + Σ w_p · P, the test's scalar loss.
        w_c: Tensor<3>,
        w_p: Tensor<4>,
    }

    fn inputs(device: &Device) -> Inputs {
        Inputs {
            q: normal([B, LQ, W], 0.0, 1.5, 1, device),
            // K strided: the transpose of a [B, W, LK] tensor.
            k: normal([B, W, LK], 0.0, 1.5, 2, device).swap_dims(1, 2),
            v: normal([B, LK, W], 0.0, 1.0, 3, device),
            w_c: normal([B, LQ, W], 0.0, 1.0, 4, device),
            w_p: normal([B, H, LQ, LK], 0.0, 1.0, 5, device),
        }
    }

    fn loss(x: &Inputs, p: Tensor<4>, c: Tensor<3>) -> Tensor<1> {
        (c * x.w_c.clone()).sum() + (p * x.w_p.clone()).sum()
    }

    fn fused(q: &Tensor<3>, k: &Tensor<3>, v: &Tensor<3>) -> (Tensor<4>, Tensor<3>) {
        let p = probabilities(q, k, H).expect("flex");
        let c = context(&p, v).expect("flex");
        (p, c)
    }

    #[test]
    fn the_kernels_match_the_composed_ops_in_value_and_gradient() {
        let device = Device::flex().autodiff();
        let x = inputs(&device);
        let run = |kernel: bool| {
            let (q, k, v) = (
                x.q.clone().require_grad(),
                x.k.clone().require_grad(),
                x.v.clone().require_grad(),
            );
            let (p, c) = if kernel {
                fused(&q, &k, &v)
            } else {
                reference(q.clone(), k.clone(), v.clone())
            };
            let grads = loss(&x, p.clone(), c.clone()).backward();
            let g = |t: &Tensor<3>| t.grad(&grads).expect("a gradient");
            (p.inner(), c.inner(), [g(&q), g(&k), g(&v)])
        };
        let (pf, cf, gf) = run(true);
        let (pr, cr, gr) = run(false);
        assert!(max_abs_diff(pf.clone(), pr) < 1e-5);
        assert!(max_abs_diff(cf, cr) < 1e-5);
        for (a, b) in gf.into_iter().zip(gr) {
            assert!(to_host(b.clone()).iter().any(|g| g.abs() > 1e-2));
            let diff = max_abs_diff(a, b);
            assert!(diff < 1e-5, "gradient off by {diff}");
        }
        let sums = to_host(pf.sum_dim(3));
        assert!(sums.iter().all(|s| (s - 1.0).abs() < 1e-5));
        // Inference (no autodiff) takes the kernels too, with the same values.
        let plain = inputs(&Device::flex());
        let (pp, cp) = fused(&plain.q, &plain.k, &plain.v);
        let (rp, rc) = reference(plain.q, plain.k, plain.v);
        assert!(max_abs_diff(pp, rp) < 1e-5);
        assert!(max_abs_diff(cp, rc) < 1e-5);
    }

    /// The directional derivative of the loss along a random direction of (Q, K, V), by
    /// central differences on the kernels' forward, against their backward.
    #[test]
    fn the_gradients_match_finite_differences() {
        let device = Device::flex();
        let x = inputs(&device);
        let dir = |seed| normal([B, LQ.max(LK), W], 0.0, 1.0, seed, &device);
        let (dq, dk, dv) = (
            dir(11).narrow(1, 0, LQ),
            dir(12).narrow(1, 0, LK),
            dir(13).narrow(1, 0, LK),
        );
        let h = 1e-3;
        let at = |s: f64| {
            let q = x.q.clone() + dq.clone().mul_scalar(s);
            let k = x.k.clone() + dk.clone().mul_scalar(s);
            let v = x.v.clone() + dv.clone().mul_scalar(s);
            let (p, c) = fused(&q, &k, &v);
            loss(&x, p, c).into_scalar::<f32>() as f64
        };
        let fd = (at(h) - at(-h)) / (2.0 * h);

        let ad = Device::flex().autodiff();
        let lift = |t: &Tensor<3>| Tensor::<3>::from_data(t.to_data(), &ad).require_grad();
        let (q, k, v) = (lift(&x.q), lift(&x.k), lift(&x.v));
        let xa = Inputs {
            q: q.clone(),
            k: k.clone(),
            v: v.clone(),
            w_c: Tensor::from_data(x.w_c.to_data(), &ad),
            w_p: Tensor::from_data(x.w_p.to_data(), &ad),
        };
        let (p, c) = fused(&q, &k, &v);
        let grads = loss(&xa, p, c).backward();
        let dot = |t: &Tensor<3>, d: &Tensor<3>| {
            let g = t.grad(&grads).expect("a gradient");
            (g * Tensor::<3>::from_data(d.to_data(), &Device::flex()))
                .sum()
                .into_scalar::<f32>() as f64
        };
        let analytic = dot(&q, &dq) + dot(&k, &dk) + dot(&v, &dv);
        assert!(analytic.abs() > 1.0, "a non-trivial derivative: {analytic}");
        assert!(
            (fd - analytic).abs() < 5e-3 * analytic.abs(),
            "finite difference {fd}, backward {analytic}"
        );
    }

    #[test]
    fn the_values_do_not_depend_on_the_thread_count() {
        let device = Device::flex();
        let x = inputs(&device);
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("a pool");
        let (p1, c1) = one.install(|| fused(&x.q, &x.k, &x.v));
        let (p2, c2) = fused(&x.q, &x.k, &x.v);
        assert_eq!(to_host(p1), to_host(p2));
        assert_eq!(to_host(c1), to_host(c2));
    }

    #[test]
    fn shapes_that_do_not_split_into_heads_are_declined() {
        let device = Device::flex();
        let q = normal([1, 3, 10], 0.0, 1.0, 1, &device);
        assert!(probabilities(&q, &q, 3).is_none());
        assert!(probabilities(&q, &q, 0).is_none());
        assert!(probabilities(&q, &q, 2).is_some());
    }
}
