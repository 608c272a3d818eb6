//! e^x in f32 without a call into libm, written so the compiler vectorises a loop of it (no
//! branches, no table): range reduction x = n ln 2 + r with |r| ≤ ln 2 / 2, Cephes' degree-6
//! polynomial for e^r, and 2^n built in the exponent bits. Within 2 ulp of libm's `expf` on
//! [−87, 88] (tested); the softmax kernels use it, where libm's scalar call was a tenth of
//! the inference time.

/// Below this, e^x is clamped to e^LOWEST (the smallest normal f32, 1.2e-38).
const LOWEST: f32 = -87.336_54;
/// Above this, e^x is clamped to e^HIGHEST (2^127 is the largest power the bits can hold).
const HIGHEST: f32 = 88.0;

/// e^x, f32. NaN stays NaN; x below −87.34 gives 1.2e-38 (not a subnormal or 0), x above 88
/// gives e^88 (not e^x up to 88.72 or infinity): neither range occurs in a softmax, whose
/// arguments are at most 0.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    const LOG2_E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split so that n · LN2_HI is exact for the n that occur.
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // 1.5 · 2^23: adding and subtracting it rounds to the nearest integer (no SSE4.1 needed).
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(LOWEST, HIGHEST);
    let n = (x * LOG2_E + ROUND) - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let mut p = 1.987_569_1e-4_f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let e_r = p * r * r + r + 1.0;
    e_r * two_n(n)
}

/// 2^n for an integer-valued `n` ∈ [−126, 127] (as `exp_f32` makes it), built in the exponent
/// bits without a float-to-int conversion: n + 127 + 1.5·2^23 holds n + 127 ∈ [1, 254] in its
/// low mantissa bits, and 23 places left they are the exponent field (the bits above shift
/// out). An `as i32` here is a saturating conversion that stops the loop from vectorising
/// (eight scalar conversions per vector, session 25); the result is the same bits (tested).
#[inline(always)]
fn two_n(n: f32) -> f32 {
    const BIASED: f32 = 127.0 + 12_582_912.0;
    f32::from_bits((n + BIASED).to_bits() << 23)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in units in the last place between two positive finite floats.
    fn ulps(a: f32, b: f32) -> u32 {
        a.to_bits().abs_diff(b.to_bits())
    }

    #[test]
    fn matches_libm_within_two_ulp_over_the_range() {
        let mut worst = 0;
        let mut x = -87.0f32;
        while x <= 88.0 {
            let u = ulps(exp_f32(x), x.exp());
            assert!(
                u <= 2,
                "exp({x}): {} against {} ({u} ulp)",
                exp_f32(x),
                x.exp()
            );
            worst = worst.max(u);
            x += 0.000_731;
        }
        // Exact where it must be.
        assert_eq!(exp_f32(0.0), 1.0);
        assert!(worst >= 1, "the sweep must reach inexact values");
    }

    #[test]
    fn two_n_is_the_power_built_by_an_integer_conversion() {
        for n in -126..=127 {
            let reference = f32::from_bits(((n + 127) as u32) << 23);
            assert_eq!(two_n(n as f32).to_bits(), reference.to_bits(), "2^{n}");
            assert_eq!(two_n(n as f32), 2f32.powi(n));
        }
    }

    #[test]
    fn the_ends_clamp_and_nan_stays_nan() {
        assert!(exp_f32(f32::NAN).is_nan());
        assert_eq!(exp_f32(-1000.0), exp_f32(LOWEST));
        assert!(exp_f32(f32::NEG_INFINITY) > 0.0 && exp_f32(f32::NEG_INFINITY) < 1.2e-38 * 1.01);
        assert_eq!(exp_f32(1000.0), exp_f32(HIGHEST));
        assert!(exp_f32(HIGHEST).is_finite());
    }
}
