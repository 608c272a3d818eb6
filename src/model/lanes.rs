//! Lane-parallel reductions, the attention softmax rows built on them, and [`with_avx2`]: a
//! kernel compiled a second time for AVX2 and chosen at run time.
//!
//! A sum written `row.iter().sum()` is one chain of dependent additions (the compiler may not
//! reorder float adds), and the crate is built for baseline x86-64 (SSE2), so a softmax row of
//! 192 scores cost several times its arithmetic (session 25: 4 ms of the 5.5 ms of a 192 × 192
//! attention's weights, next to 1.4 ms of gemm). Here sums, maxima and dot products run in
//! [`LANES`] independent accumulators combined in a fixed order, and the kernels have an AVX2
//! copy (`#[target_feature]`, picked by `is_x86_feature_detected!`, so the binary still runs on
//! CPUs without it). Both copies do the same IEEE operations in the same order (no FMA
//! contraction), so the values do not depend on which one ran (tested, bit for bit).

use std::sync::atomic::{AtomicBool, Ordering};

/// Defines a function twice: as written (baseline x86-64 or any other target) and compiled for
/// AVX2 (`#[target_feature]`: closures written in the body, such as rayon's per-row tasks,
/// inherit it, and `#[inline(always)]` helpers are inlined into it); the function runs the AVX2
/// copy where [`has_avx2`]. Both copies do the same IEEE operations in the same order (no FMA
/// contraction without fast-math), so they give the same bits; only the vector width differs.
macro_rules! with_avx2 {
    ($(#[$attr:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty $body:block) => {
        $(#[$attr])*
        $vis fn $name($($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                fn wide($($arg: $ty),*) -> $ret $body
                if $crate::model::lanes::has_avx2() {
                    // SAFETY: the CPU has AVX2 (checked just above).
                    return unsafe { wide($($arg),*) };
                }
            }
            fn base($($arg: $ty),*) -> $ret $body
            base($($arg),*)
        }
    };
    ($(#[$attr:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$attr])*
        $vis fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                fn wide($($arg: $ty),*) $body
                if $crate::model::lanes::has_avx2() {
                    // SAFETY: the CPU has AVX2 (checked just above).
                    return unsafe { wide($($arg),*) };
                }
            }
            fn base($($arg: $ty),*) $body
            base($($arg),*)
        }
    };
}
pub(crate) use with_avx2;

/// Independent accumulators of a reduction.
pub const LANES: usize = 8;

/// `Σ x` in [`LANES`] partial sums combined in a fixed order.
#[inline(always)]
pub fn lane_sum(x: &[f32]) -> f32 {
    lane_sum_of(x, |v| v)
}

/// `Σ f(x_i)` in [`LANES`] partial sums combined in a fixed order (`f` is applied element-wise,
/// so the loop vectorises).
#[inline(always)]
pub fn lane_sum_of(x: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut acc = [0.0f32; LANES];
    let mut chunks = x.chunks_exact(LANES);
    for c in &mut chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += f(v);
        }
    }
    let tail: f32 = chunks.remainder().iter().map(|&v| f(v)).sum();
    combine(acc) + tail
}

/// `(Σ x_i y_i, Σ x_i y_i (z_i − shift))` in [`LANES`] partial sums each, combined in a fixed
/// order (LayerNorm's backward: `Σ dy` and `Σ dy (x − μ)`).
#[inline(always)]
pub fn lane_dot_shifted(x: &[f32], y: &[f32], z: &[f32], shift: f32) -> (f32, f32) {
    let (mut a1, mut a2) = ([0.0f32; LANES], [0.0f32; LANES]);
    let (mut cx, mut cy, mut cz) = (
        x.chunks_exact(LANES),
        y.chunks_exact(LANES),
        z.chunks_exact(LANES),
    );
    for ((u, v), w) in (&mut cx).zip(&mut cy).zip(&mut cz) {
        for l in 0..LANES {
            let uv = u[l] * v[l];
            a1[l] += uv;
            a2[l] += uv * (w[l] - shift);
        }
    }
    let (mut t1, mut t2) = (0.0f32, 0.0f32);
    for ((u, v), w) in cx
        .remainder()
        .iter()
        .zip(cy.remainder())
        .zip(cz.remainder())
    {
        let uv = u * v;
        t1 += uv;
        t2 += uv * (w - shift);
    }
    (combine(a1) + t1, combine(a2) + t2)
}

/// `⟨x, y⟩` in [`LANES`] partial sums combined in a fixed order (so the loop vectorises and the
/// value is the same every time).
#[inline(always)]
pub fn lane_dot(x: &[f32], y: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let (mut cx, mut cy) = (x.chunks_exact(LANES), y.chunks_exact(LANES));
    for (a, b) in (&mut cx).zip(&mut cy) {
        for ((s, &u), &v) in acc.iter_mut().zip(a).zip(b) {
            *s += u * v;
        }
    }
    let tail: f32 = cx
        .remainder()
        .iter()
        .zip(cy.remainder())
        .map(|(u, v)| u * v)
        .sum();
    combine(acc) + tail
}

#[inline(always)]
fn lane_max(x: &[f32]) -> f32 {
    let mut acc = [f32::NEG_INFINITY; LANES];
    let mut chunks = x.chunks_exact(LANES);
    for c in &mut chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a = a.max(v);
        }
    }
    let tail = chunks
        .remainder()
        .iter()
        .copied()
        .fold(f32::NEG_INFINITY, f32::max);
    acc.into_iter().fold(tail, f32::max)
}

#[inline(always)]
fn combine(a: [f32; LANES]) -> f32 {
    ((a[0] + a[4]) + (a[1] + a[5])) + ((a[2] + a[6]) + (a[3] + a[7]))
}

/// Set by [`set_baseline_only`]: every kernel takes its baseline copy.
static BASELINE_ONLY: AtomicBool = AtomicBool::new(false);

/// Makes every kernel of [`with_avx2`] run its baseline copy (`true`) or the AVX2 one where the
/// CPU has it (`false`, the default). The values are the same either way (the tests compare
/// them bit for bit); only the speed differs.
pub fn set_baseline_only(on: bool) {
    // Tests that toggle hold `TOGGLE`, so one test's baseline run is not another's AVX2 run.
    BASELINE_ONLY.store(on, Ordering::Relaxed);
}

/// Held by the tests that run a kernel under both copies.
#[cfg(test)]
pub static TOGGLE: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// `f` run with the AVX2 copies and then with the baseline ones (holding [`TOGGLE`]), or `None`
/// on a CPU without AVX2, where there is one copy only.
#[cfg(test)]
pub fn both_copies<T>(f: impl Fn() -> T) -> Option<(T, T)> {
    let _held = TOGGLE.lock().unwrap_or_else(|e| e.into_inner());
    if !has_avx2() {
        return None;
    }
    let wide = f();
    set_baseline_only(true);
    let base = f();
    set_baseline_only(false);
    Some((wide, base))
}

/// Whether the kernels run their AVX2 copies: this CPU has AVX2 (cached by the standard library
/// after the first ask) and [`set_baseline_only`] is off.
pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        !BASELINE_ONLY.load(Ordering::Relaxed) && std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

with_avx2! {
/// In place, each `row`-long row of `block` (row-major): `softmax(x)`.
pub fn softmax_rows(block: &mut [f32], row: usize) {
    for r in block.chunks_mut(row.max(1)) {
        let max = lane_max(r);
        for s in r.iter_mut() {
            *s = super::fast_exp::exp_f32(*s - max);
        }
        let inv = 1.0 / lane_sum(r);
        r.iter_mut().for_each(|s| *s *= inv);
    }
}
}

with_avx2! {
/// The gradient of [`softmax_rows`] at its output `p`, for the output gradient `dp` (same
/// `row`-long rows): `out = p ⊙ (dp − Σ_row dp ⊙ p)`.
pub fn softmax_backward_rows(out: &mut [f32], p: &[f32], dp: &[f32], row: usize) {
    let row = row.max(1);
    for ((o, pr), gr) in out.chunks_mut(row).zip(p.chunks(row)).zip(dp.chunks(row)) {
        let dot = lane_dot(pr, gr);
        for ((oi, &pi), &gi) in o.iter_mut().zip(pr).zip(gr) {
            *oi = pi * (gi - dot);
        }
    }
}
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(n: usize, seed: u32) -> Vec<f32> {
        (0..n)
            .map(|i| {
                let x = (i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed);
                (x % 10_000) as f32 / 1_000.0 - 5.0
            })
            .collect()
    }

    #[test]
    fn softmax_rows_match_the_plain_formula_and_sum_to_one() {
        // Rows of 19: two full lane chunks and a tail.
        let (row, x) = (19, values(19 * 4, 3));
        let mut ours = x.clone();
        softmax_rows(&mut ours, row);
        for (o, r) in ours.chunks(row).zip(x.chunks(row)) {
            let scaled: Vec<f64> = r.iter().map(|&v| v as f64).collect();
            let max = scaled.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let sum: f64 = scaled.iter().map(|v| (v - max).exp()).sum();
            for (a, s) in o.iter().zip(&scaled) {
                assert!((*a as f64 - (s - max).exp() / sum).abs() < 1e-6);
            }
            assert!((o.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        }
    }

    #[test]
    fn the_backward_is_the_softmax_jacobian_product() {
        let row = 11;
        let mut p = values(row * 3, 5);
        softmax_rows(&mut p, row);
        let dp = values(row * 3, 9);
        let mut ours = vec![0.0; p.len()];
        softmax_backward_rows(&mut ours, &p, &dp, row);
        for ((o, pr), gr) in ours.chunks(row).zip(p.chunks(row)).zip(dp.chunks(row)) {
            for i in 0..row {
                // Σ_j dp_j ∂p_j/∂x_i with ∂p_j/∂x_i = p_j (δ_ij − p_i).
                let exact: f64 = (0..row)
                    .map(|j| {
                        let delta = if i == j { 1.0 } else { 0.0 };
                        gr[j] as f64 * pr[j] as f64 * (delta - pr[i] as f64)
                    })
                    .sum::<f64>();
                assert!((o[i] as f64 - exact).abs() < 1e-5, "{} vs {exact}", o[i]);
            }
        }
    }

    #[test]
    fn the_avx2_copies_give_the_same_bits_as_the_baseline() {
        let (row, x) = (37, values(37 * 6, 1));
        let dp = values(x.len(), 2);
        let run = || {
            let mut p = x.clone();
            softmax_rows(&mut p, row);
            let mut g = vec![0.0; x.len()];
            softmax_backward_rows(&mut g, &p, &dp, row);
            (p, g)
        };
        match both_copies(run) {
            Some((wide, base)) => assert_eq!(wide, base),
            None => eprintln!("no AVX2 on this CPU: one copy only, nothing to compare"),
        }
    }
}
