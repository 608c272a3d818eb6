//! Matrix products whose output buffer is written once, with a hand-written backward.
//!
//! burn-flex 0.22.1 allocates every matmul output with `FlexTensor::empty`: a zero-filled
//! `Vec<u8>` that `Bytes::from_bytes_vec` then copies into a fresh 16-byte-aligned allocation
//! (it checks the element type's alignment, 1 for `u8`, not the pointer's). In `perf` of the
//! stage-2 training step that allocation was 10–11% of all samples (`memcpy` 7%, `memset` and
//! page faults 3% each), next to 40% in gemm itself. Here the same gemm calls (same strides, same
//! parallelism, so the same values) write straight into an uninitialised `Vec<f32>` that becomes
//! the tensor without a copy; the backward's two products (`dA = dC · Bᵀ`, `dB = Aᵀ · dC`, as
//! burn's) do the same.
//!
//! On Flex (with or without autodiff, without checkpointing) and with equal batch dimensions
//! (or 2-D operands) the kernel runs; otherwise burn's `matmul` does. [`linear`] is a
//! `nn::Linear` forward through it. Tested against burn's products in value and gradient.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::flex::FlexTensor;
use burn::backend::Flex;
use burn::nn::Linear;
use burn::prelude::*;
use rayon::prelude::*;

use super::layers::flex_op2;

/// Multiply-adds of one product past which gemm splits it over the threads (burn-flex's
/// `PARALLEL_THRESHOLD`, so the split, and the values, are burn's).
const PARALLEL_OPS: usize = 192 * 192 * 192;

/// Multiply-adds of a batched product past which its matrices go to the threads one each
/// (burn-flex's `BATCH_PARALLEL_THRESHOLD`).
const BATCH_PARALLEL_OPS: usize = 128 * 128 * 128;

/// `lhs` `[.., M, K]` × `rhs` `[.., K, N]` → `[.., M, N]`, any rank ≥ 2. The fused path takes
/// equal batch dimensions; broadcast batches go to burn's `matmul` (same values).
pub fn matmul<const D: usize>(lhs: Tensor<D>, rhs: Tensor<D>) -> Tensor<D> {
    fused(&lhs, &rhs).unwrap_or_else(|| lhs.matmul(rhs))
}

/// `nn::Linear` on `x` `[.., C_in]` → `[.., C_out]`: the leading dimensions folded into the
/// rows of one `[rows, C_in] × [C_in, C_out]` product (as burn's `linear` does for a float
/// weight), then the bias added.
pub fn linear<const D: usize>(layer: &Linear, x: Tensor<D>) -> Tensor<D> {
    let dims = x.dims();
    let c_in = dims[D - 1];
    let rows = x.shape().num_elements() / c_in.max(1);
    let weight = layer.weight.val();
    let c_out = weight.dims()[1];
    let mut h = matmul(x.reshape([rows, c_in]), weight);
    if let Some(bias) = &layer.bias {
        h = h + bias.val().reshape([1, c_out]);
    }
    let mut out = dims;
    out[D - 1] = c_out;
    h.reshape(out)
}

fn supported(a: &[usize], b: &[usize]) -> bool {
    let d = a.len();
    d >= 2 && b.len() == d && a[..d - 2] == b[..d - 2] && a[d - 1] == b[d - 2]
}

fn fused<const D: usize>(lhs: &Tensor<D>, rhs: &Tensor<D>) -> Option<Tensor<D>> {
    if !supported(&lhs.dims(), &rhs.dims()) {
        return None;
    }
    flex_op2(lhs, rhs, MatmulBackward, |a, b| (product(&a, &b), (a, b)))
}

/// One operand as gemm reads it: its storage, start, and the strides of its batch dimensions,
/// rows and columns (in elements).
struct View<'a> {
    data: &'a [f32],
    start: isize,
    strides: &'a [isize],
}

impl<'a> View<'a> {
    fn of(t: &'a FlexTensor) -> Self {
        Self {
            data: t.storage::<f32>(),
            start: t.layout().start_offset() as isize,
            strides: t.layout().strides(),
        }
    }

    /// The element offset of batch matrix `index` (row-major over `batch`).
    fn offset(&self, mut index: usize, batch: &[usize]) -> isize {
        let mut off = self.start;
        for (d, &size) in batch.iter().enumerate().rev() {
            off += (index % size) as isize * self.strides[d];
            index /= size;
        }
        off
    }

    fn row_col(&self) -> (isize, isize) {
        let d = self.strides.len();
        (self.strides[d - 2], self.strides[d - 1])
    }
}

/// `a` `[.., M, K]` × `b` `[.., K, N]` (equal batch dimensions, any strides) → a contiguous
/// `[.., M, N]` tensor, its buffer written once by gemm.
fn product(a: &FlexTensor, b: &FlexTensor) -> FlexTensor {
    let a_shape = a.layout().shape();
    let b_shape = b.layout().shape();
    let d = a_shape.num_dims();
    let (m, k, n) = (a_shape[d - 2], a_shape[d - 1], b_shape[d - 1]);
    let batch: Vec<usize> = (0..d - 2).map(|i| a_shape[i]).collect();
    let batches: usize = batch.iter().product();
    let mut out_dims = batch.clone();
    out_dims.extend([m, n]);
    let len = batches * m * n;
    let shape = Shape::from(out_dims);
    if k == 0 || len == 0 {
        return FlexTensor::from_data(TensorData::new(vec![0.0f32; len], shape));
    }
    let (va, vb) = (View::of(a), View::of(b));
    let (a_rs, a_cs) = va.row_col();
    let (b_rs, b_cs) = vb.row_col();
    let mut out: Vec<f32> = Vec::with_capacity(len);
    let base = out.as_mut_ptr() as usize;
    let run = |bi: usize, parallelism: gemm::Parallelism| {
        let dst = (base as *mut f32).wrapping_add(bi * m * n);
        let lhs = va.data.as_ptr().wrapping_offset(va.offset(bi, &batch));
        let rhs = vb.data.as_ptr().wrapping_offset(vb.offset(bi, &batch));
        // SAFETY: `dst` addresses matrix `bi` of `out`'s `len` reserved elements (m·n of them,
        // row-major, written and never read: `read_dst` is false); `lhs` and `rhs` address
        // matrices within the operands' storage at their own strides, as the layouts say.
        unsafe {
            gemm::gemm(
                m,
                n,
                k,
                dst,
                1,
                n as isize,
                false,
                lhs,
                a_cs,
                a_rs,
                rhs,
                b_cs,
                b_rs,
                0.0f32,
                1.0f32,
                false,
                false,
                false,
                parallelism,
            );
        }
    };
    let per_matrix = m * n * k;
    if d == 2 {
        run(0, parallelism_for(per_matrix));
    } else {
        let total = batches * per_matrix;
        let batch_parallel = batches >= 4 && total >= BATCH_PARALLEL_OPS;
        if per_matrix >= PARALLEL_OPS && !batch_parallel {
            (0..batches).for_each(|bi| run(bi, gemm::Parallelism::Rayon(0)));
        } else if total >= BATCH_PARALLEL_OPS && batches > 1 {
            (0..batches)
                .into_par_iter()
                .for_each(|bi| run(bi, gemm::Parallelism::None));
        } else {
            (0..batches).for_each(|bi| run(bi, gemm::Parallelism::None));
        }
    }
    // SAFETY: every one of the `len` elements was written by the gemm calls above (each of
    // the `batches` matrices, all m·n of its entries, k > 0).
    unsafe { out.set_len(len) };
    FlexTensor::from_data(TensorData::new(out, shape))
}

fn parallelism_for(ops: usize) -> gemm::Parallelism {
    if ops >= PARALLEL_OPS {
        gemm::Parallelism::Rayon(0)
    } else {
        gemm::Parallelism::None
    }
}

#[derive(Debug)]
struct MatmulBackward;

impl Backward<Flex, 2> for MatmulBackward {
    /// The operands A and B.
    type State = (FlexTensor, FlexTensor);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad = grads.consume::<Flex>(&ops.node);
        let [node_a, node_b] = ops.parents;
        let (a, b) = ops.state;
        let d = a.layout().shape().num_dims();
        if let Some(node) = node_a {
            grads.register::<Flex>(node.id, product(&grad, &b.transpose(d - 2, d - 1)));
        }
        if let Some(node) = node_b {
            grads.register::<Flex>(node.id, product(&a.transpose(d - 2, d - 1), &grad));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::layers::to_host;
    use crate::model::test_tensors::{max_abs_diff, normal};
    use burn::nn::LinearConfig;

    /// The kernel's values and gradients against burn's matmul, for `lhs` `[.., M, K]` and
    /// `rhs` `[.., K, N]` built by `make` (which may transpose or narrow them).
    fn check<const D: usize>(make: impl Fn(&Device) -> (Tensor<D>, Tensor<D>)) {
        let device = Device::flex().autodiff();
        let (a, b) = make(&device);
        let w = {
            let mut dims = a.dims();
            dims[D - 1] = b.dims()[D - 1];
            normal(dims, 0.0, 1.0, 9, &device)
        };
        let run = |ours: bool| {
            let (a, b) = (a.clone().require_grad(), b.clone().require_grad());
            let y = if ours {
                fused(&a, &b).expect("the kernel takes these operands")
            } else {
                a.clone().matmul(b.clone())
            };
            let grads = (y.clone() * w.clone()).sum().backward();
            (
                y.inner(),
                a.grad(&grads).expect("dA"),
                b.grad(&grads).expect("dB"),
            )
        };
        let (y, ga, gb) = run(true);
        let (y_ref, ga_ref, gb_ref) = run(false);
        assert!(max_abs_diff(y, y_ref) < 1e-5);
        assert!(to_host(ga.clone()).iter().any(|g| g.abs() > 1e-2));
        assert!(max_abs_diff(ga, ga_ref) < 1e-5);
        assert!(max_abs_diff(gb, gb_ref) < 1e-5);
    }

    #[test]
    fn two_d_products_match_burns_in_value_and_gradient() {
        check(|dev| {
            (
                normal([7, 5], 0.0, 1.0, 1, dev),
                normal([5, 3], 0.0, 1.0, 2, dev),
            )
        });
        // A transposed and a narrowed operand (strided views, no copy).
        check(|dev| {
            (
                normal([5, 7], 0.0, 1.0, 3, dev).swap_dims(0, 1),
                normal([5, 6], 0.0, 1.0, 4, dev).narrow(1, 2, 3),
            )
        });
        // Large enough for gemm to split it over the threads.
        check(|dev| {
            (
                normal([200, 190], 0.0, 1.0, 5, dev),
                normal([190, 200], 0.0, 1.0, 6, dev),
            )
        });
    }

    #[test]
    fn batched_products_match_burns_in_value_and_gradient() {
        check(|dev| {
            (
                normal([2, 3, 4, 5], 0.0, 1.0, 7, dev),
                normal([2, 3, 5, 6], 0.0, 1.0, 8, dev),
            )
        });
        // Attention's shapes: keys transposed as a view; enough work for the batch split.
        check(|dev| {
            (
                normal([4, 2, 64, 16], 0.0, 1.0, 10, dev),
                normal([4, 2, 64, 16], 0.0, 1.0, 11, dev).swap_dims(2, 3),
            )
        });
        // A permuted batch (the batch strides are not row-major).
        check(|dev| {
            (
                normal([3, 2, 4, 5], 0.0, 1.0, 12, dev).swap_dims(0, 1),
                normal([2, 3, 5, 2], 0.0, 1.0, 13, dev),
            )
        });
    }

    #[test]
    fn broadcast_batches_and_other_backends_take_burns_product() {
        let dev = Device::flex();
        let a = normal([2, 4, 5], 0.0, 1.0, 1, &dev);
        let b = normal([1, 5, 3], 0.0, 1.0, 2, &dev);
        assert!(fused(&a, &b).is_none());
        assert!(max_abs_diff(matmul(a.clone(), b.clone()), a.matmul(b)) < 1e-6);
        // Inference (no autodiff) takes the kernel, with the same values.
        let a = normal([6, 5], 0.0, 1.0, 3, &dev);
        let b = normal([5, 4], 0.0, 1.0, 4, &dev);
        let ours = fused(&a, &b).expect("flex");
        assert!(max_abs_diff(ours, a.matmul(b)) < 1e-6);
    }

    #[test]
    fn linear_matches_burns_layer_in_value_and_gradient() {
        let device = Device::flex().autodiff();
        for bias in [true, false] {
            let layer = LinearConfig::new(6, 4).with_bias(bias).init(&device);
            let x = normal([2, 3, 6], 0.0, 1.0, 5, &device).require_grad();
            let w = normal([2, 3, 4], 0.0, 1.0, 6, &device);
            let ours = linear(&layer, x.clone());
            let theirs = layer.forward(x.clone());
            assert!(max_abs_diff(ours.clone().inner(), theirs.clone().inner()) < 1e-6);
            let g_ours = (ours * w.clone()).sum().backward();
            let g_theirs = (theirs * w.clone()).sum().backward();
            let wg = |g: &_| layer.weight.val().grad(g).expect("dW");
            assert!(max_abs_diff(wg(&g_ours), wg(&g_theirs)) < 1e-5);
            assert!(
                max_abs_diff(x.grad(&g_ours).expect("dx"), x.grad(&g_theirs).expect("dx")) < 1e-5
            );
            if let Some(b) = &layer.bias {
                let bg = |g: &_| b.val().grad(g).expect("db");
                assert!(max_abs_diff(bg(&g_ours), bg(&g_theirs)) < 1e-5);
            }
        }
    }
}
