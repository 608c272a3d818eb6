//! Colour maps for per-point scalars (Rerun's `Points3D` has no colour map of its own, so the
//! colours are computed here and the raw values are logged beside them).
//!
//! - [`viridis`]: perceptually uniform, dark purple → yellow; used for probabilities and weights.
//! - [`turbo`]: high contrast rainbow; used for the distance features.
//! - [`LogScale`]: maps a probability to [0, 1] on a log scale below the cloud's maximum, so a
//!   few peaked modes stand out from a flat background instead of all but the top point
//!   looking the same.

/// sRGB colour, 0–255.
pub type Rgb = [u8; 3];

/// Viridis (matplotlib), sampled at 0, 1/8, …, 1; linear interpolation in between.
const VIRIDIS: [Rgb; 9] = [
    [68, 1, 84],
    [72, 40, 120],
    [62, 73, 137],
    [49, 104, 142],
    [38, 130, 142],
    [31, 158, 137],
    [53, 183, 121],
    [110, 206, 88],
    [253, 231, 37],
];

/// Viridis at `t` ∈ [0, 1] (clamped; NaN maps to 0).
pub fn viridis(t: f32) -> Rgb {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let x = t * (VIRIDIS.len() - 1) as f32;
    let i = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - i as f32;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    std::array::from_fn(|c| (a[c] as f32 + (b[c] as f32 - a[c] as f32) * f).round() as u8)
}

/// Turbo at `t` ∈ [0, 1] (clamped; NaN maps to 0): the polynomial fit used by Rerun's viewer.
pub fn turbo(t: f32) -> Rgb {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let (t2, t3) = (t * t, t * t * t);
    let (t4, t5) = (t2 * t2, t3 * t2);
    let c = |a: [f32; 6]| {
        ((a[0] + a[1] * t + a[2] * t2 + a[3] * t3 + a[4] * t4 + a[5] * t5).clamp(0.0, 1.0) * 255.0)
            .round() as u8
    };
    [
        c([
            0.135_721_38,
            4.615_392_6,
            -42.660_324,
            132.131_08,
            -152.942_4,
            59.286_38,
        ]),
        c([
            0.091_402_61,
            2.194_188_4,
            4.842_966_6,
            -14.185_033,
            4.277_298_6,
            2.829_566,
        ]),
        c([
            0.106_673_3,
            12.641_946,
            -60.582_05,
            110.362_77,
            -89.903_11,
            27.348_25,
        ]),
    ]
}

/// A log scale below the maximum of a set of non-negative values: `max` maps to 1,
/// `max · 10^-decades` and below map to 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LogScale {
    /// The largest value (maps to 1).
    pub max: f32,
    /// How many decades below `max` the scale spans.
    pub decades: f32,
}

impl LogScale {
    /// The scale for `values` (`max` of the finite values; 0 when there are none).
    pub fn fit(values: &[f32], decades: f32) -> Self {
        let max = values
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .fold(0.0f32, f32::max);
        Self { max, decades }
    }

    /// `v` mapped to [0, 1]. When all values are equal (e.g. a uniform prior), every value maps to 1.
    pub fn normalize(&self, v: f32) -> f32 {
        if self.max <= 0.0 || self.max.is_nan() {
            return 1.0;
        }
        if !v.is_finite() || v <= 0.0 {
            return 0.0;
        }
        (1.0 + (v / self.max).log10() / self.decades).clamp(0.0, 1.0)
    }

    /// The value at position `t` ∈ [0, 1] of the scale (inverse of [`Self::normalize`]).
    pub fn value_at(&self, t: f32) -> f32 {
        self.max * 10f32.powf((t - 1.0) * self.decades)
    }

    /// Colours for `values` with `map`.
    pub fn colors(&self, values: &[f32], map: fn(f32) -> Rgb) -> Vec<Rgb> {
        values.iter().map(|&v| map(self.normalize(v))).collect()
    }
}

/// A linear scale from 0 to `max`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearScale {
    /// The value that maps to 1.
    pub max: f32,
}

impl LinearScale {
    /// The scale from 0 to the largest finite value of `values`.
    pub fn fit(values: &[f32]) -> Self {
        let max = values
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .fold(0.0f32, f32::max);
        Self { max }
    }

    /// `v / max`, clamped to [0, 1] (0 when `max` is 0).
    pub fn normalize(&self, v: f32) -> f32 {
        if self.max > 0.0 && v.is_finite() {
            (v / self.max).clamp(0.0, 1.0)
        } else {
            0.0
        }
    }
}

/// Distinct colours for targets (and the samples that land nearest them): Tableau 10.
pub const TARGET_PALETTE: [Rgb; 10] = [
    [78, 121, 167],
    [242, 142, 43],
    [225, 87, 89],
    [118, 183, 178],
    [89, 161, 79],
    [237, 201, 72],
    [176, 122, 161],
    [255, 157, 167],
    [156, 117, 95],
    [186, 176, 172],
];

/// The colour of target `i` (the palette repeats after 10).
pub fn target_color(i: usize) -> Rgb {
    TARGET_PALETTE[i % TARGET_PALETTE.len()]
}

/// Placement colour for a success.
pub const SUCCESS: Rgb = [40, 200, 80];
/// Placement colour for a failure.
pub const FAILURE: Rgb = [230, 40, 40];
/// The refiner's crop of the anchor (orange).
pub const REFINE_CROP: Rgb = [255, 150, 30];
/// Placement colour where no oracle judged it.
pub const UNKNOWN: Rgb = [170, 170, 170];
/// Latent-sweep outcome colours, in the order of [`SWEEP_OUTCOMES`].
pub const SWEEP_COLORS: [Rgb; 6] = [
    SUCCESS,
    FAILURE,
    [255, 150, 30],
    [150, 80, 230],
    [235, 215, 40],
    UNKNOWN,
];
/// The outcome classes of the latent sweep (`SweptPoint::outcome`), in legend order.
pub const SWEEP_OUTCOMES: [&str; 6] = [
    "hangs",
    "collision",
    "fell",
    "missed_peg",
    "wrong_orientation",
    "unjudged",
];

/// The colour of a sweep outcome class (grey for any class not in [`SWEEP_OUTCOMES`]).
pub fn sweep_color(outcome: &str) -> Rgb {
    SWEEP_OUTCOMES
        .iter()
        .position(|o| *o == outcome)
        .map_or(UNKNOWN, |i| SWEEP_COLORS[i])
}
/// Observed clouds (neutral, so the heatmaps read against them).
pub const OBSERVED_ACTION: Rgb = [200, 160, 110];
/// Observed anchor.
pub const OBSERVED_ANCHOR: Rgb = [120, 120, 130];
/// p_A marker.
pub const LATENT_ACTION: Rgb = [255, 0, 255];
/// p_B marker.
pub const LATENT_ANCHOR: Rgb = [0, 230, 255];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn viridis_ends_and_clamps() {
        assert_eq!(viridis(0.0), [68, 1, 84]);
        assert_eq!(viridis(1.0), [253, 231, 37]);
        assert_eq!(viridis(-3.0), viridis(0.0));
        assert_eq!(viridis(7.0), viridis(1.0));
        assert_eq!(viridis(f32::NAN), viridis(0.0));
        assert_eq!(viridis(0.5), [38, 130, 142]);
    }

    #[test]
    fn turbo_is_blue_to_red() {
        let lo = turbo(0.1);
        let hi = turbo(0.9);
        assert!(lo[2] > lo[0], "{lo:?}");
        assert!(hi[0] > hi[2], "{hi:?}");
    }

    #[test]
    fn log_scale_separates_peaks_from_background() {
        // Two modes of 0.45 over a flat background of 1e-4.
        let mut p = vec![1e-4f32; 1000];
        p[10] = 0.45;
        p[500] = 0.45;
        let s = LogScale::fit(&p, 3.0);
        assert_eq!(s.normalize(0.45), 1.0);
        let bg = s.normalize(1e-4);
        assert!(bg < 0.01, "{bg}");
        assert!((s.normalize(0.045) - 2.0 / 3.0).abs() < 1e-5);
        assert!((s.value_at(s.normalize(0.01)) - 0.01).abs() < 1e-6);
    }

    #[test]
    fn log_scale_uniform_is_flat() {
        let p = vec![1.0 / 512.0; 512];
        let s = LogScale::fit(&p, 3.0);
        assert!(p.iter().all(|&v| s.normalize(v) == 1.0));
        let z = LogScale::fit(&[0.0, 0.0], 3.0);
        assert_eq!(z.normalize(0.0), 1.0);
    }

    #[test]
    fn linear_scale() {
        let s = LinearScale::fit(&[0.0, 0.5, 2.0]);
        assert_eq!(s.normalize(1.0), 0.5);
        assert_eq!(LinearScale::fit(&[]).normalize(1.0), 0.0);
    }
}
