//! Augmentations of method.md for training clouds: synthetic occlusion (a plane cut on the
//! mug, a ball removed from the rack), farthest-point or random downsampling to a point
//! budget, Gaussian noise (σ = 1 mm). Points in metres, any frame.

use nalgebra::{Point3, Vector3};
use rand::Rng;

/// Probability of an occlusion per object.
pub const OCCLUSION_PROBABILITY: f64 = 0.8;
/// Plane-cut standoff on the mug, metres.
pub const PLANE_STANDOFF_M: f64 = 0.04;
/// Radius range of the ball removed from the rack, metres.
pub const BALL_RADIUS_M: (f64, f64) = (0.025, 0.1);
/// Noise standard deviation, metres.
pub const NOISE_SIGMA_M: f64 = 0.001;
/// Probability of farthest-point (vs random) downsampling.
pub const FPS_PROBABILITY: f64 = 0.5;

/// A standard normal draw (Box–Muller).
pub fn standard_normal(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A uniformly random unit vector.
pub fn random_direction(rng: &mut impl Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            standard_normal(rng),
            standard_normal(rng),
            standard_normal(rng),
        );
        let n = v.norm();
        if n > 1e-9 {
            return v / n;
        }
    }
}

/// Plane cut: pick a random point, the plane normal from the centroid towards it, the plane
/// `standoff_m` back from the point towards the centroid; keep the points behind the plane.
/// Returns the kept points (the input when fewer than `min_keep` would remain).
pub fn plane_occlusion(
    points: &[Point3<f64>],
    standoff_m: f64,
    min_keep: usize,
    rng: &mut impl Rng,
) -> Vec<Point3<f64>> {
    if points.is_empty() {
        return Vec::new();
    }
    let centroid =
        Point3::from(points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len() as f64);
    let pick = points[rng.random_range(0..points.len())];
    let Some(normal) = (pick - centroid).try_normalize(1e-9) else {
        return points.to_vec();
    };
    let origin = pick - normal * standoff_m;
    let kept: Vec<Point3<f64>> = points
        .iter()
        .copied()
        .filter(|p| (p - origin).dot(&normal) < 0.0)
        .collect();
    if kept.len() < min_keep {
        points.to_vec()
    } else {
        kept
    }
}

/// Ball removal: drop the points within `radius_m` of a random point of the cloud. Returns the
/// input when fewer than `min_keep` would remain.
pub fn ball_occlusion(
    points: &[Point3<f64>],
    radius_m: f64,
    min_keep: usize,
    rng: &mut impl Rng,
) -> Vec<Point3<f64>> {
    if points.is_empty() {
        return Vec::new();
    }
    let centre = points[rng.random_range(0..points.len())];
    let kept: Vec<Point3<f64>> = points
        .iter()
        .copied()
        .filter(|p| (p - centre).norm() > radius_m)
        .collect();
    if kept.len() < min_keep {
        points.to_vec()
    } else {
        kept
    }
}

/// Farthest-point sampling of `k` indices, starting from a random point.
pub fn farthest_point_indices(points: &[Point3<f64>], k: usize, rng: &mut impl Rng) -> Vec<usize> {
    let n = points.len();
    if n == 0 || k == 0 {
        return Vec::new();
    }
    let k = k.min(n);
    let mut chosen = Vec::with_capacity(k);
    let mut dist = vec![f64::INFINITY; n];
    let mut current = rng.random_range(0..n);
    for _ in 0..k {
        chosen.push(current);
        let c = points[current];
        let mut best = (0, -1.0);
        for (i, p) in points.iter().enumerate() {
            let d = (p - c).norm_squared();
            if d < dist[i] {
                dist[i] = d;
            }
            if dist[i] > best.1 {
                best = (i, dist[i]);
            }
        }
        current = best.0;
    }
    chosen
}

/// Exactly `k` points: farthest-point sampling (probability `fps_probability`) or a random
/// subset; when the cloud has fewer than `k`, all of them plus random repeats.
pub fn downsample(
    points: &[Point3<f64>],
    k: usize,
    fps_probability: f64,
    rng: &mut impl Rng,
) -> Vec<Point3<f64>> {
    let n = points.len();
    if n == 0 {
        return Vec::new();
    }
    if n <= k {
        let mut out = points.to_vec();
        while out.len() < k {
            out.push(points[rng.random_range(0..n)]);
        }
        return out;
    }
    if rng.random_bool(fps_probability.clamp(0.0, 1.0)) {
        farthest_point_indices(points, k, rng)
            .into_iter()
            .map(|i| points[i])
            .collect()
    } else {
        rand::seq::index::sample(rng, n, k)
            .into_iter()
            .map(|i| points[i])
            .collect()
    }
}

/// Adds isotropic Gaussian noise of `sigma_m` to every point.
pub fn add_noise(points: &mut [Point3<f64>], sigma_m: f64, rng: &mut impl Rng) {
    for p in points {
        p.x += sigma_m * standard_normal(rng);
        p.y += sigma_m * standard_normal(rng);
        p.z += sigma_m * standard_normal(rng);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn grid() -> Vec<Point3<f64>> {
        (0..1000)
            .map(|i| {
                Point3::new(
                    (i % 10) as f64 * 0.01,
                    ((i / 10) % 10) as f64 * 0.01,
                    (i / 100) as f64 * 0.01,
                )
            })
            .collect()
    }

    #[test]
    fn downsample_gives_exactly_k() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let pts = grid();
        assert_eq!(downsample(&pts, 100, 1.0, &mut rng).len(), 100);
        assert_eq!(downsample(&pts, 100, 0.0, &mut rng).len(), 100);
        assert_eq!(downsample(&pts[..10], 25, 0.5, &mut rng).len(), 25);
    }

    #[test]
    fn farthest_points_spread_out() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let pts = grid();
        let idx = farthest_point_indices(&pts, 8, &mut rng);
        // 8 points spread over a 9 cm cube grid stay ≥ 4 cm apart (a random 8 would not).
        for a in 0..8 {
            for b in a + 1..8 {
                assert!((pts[idx[a]] - pts[idx[b]]).norm() > 0.04);
            }
        }
    }

    #[test]
    fn occlusions_remove_points_and_respect_the_minimum() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let pts = grid();
        let cut = ball_occlusion(&pts, 0.03, 10, &mut rng);
        assert!(cut.len() < pts.len());
        let cut = plane_occlusion(&pts, 0.04, 10, &mut rng);
        assert!(cut.len() < pts.len() && cut.len() >= 10);
        assert_eq!(ball_occlusion(&pts, 1.0, 10, &mut rng).len(), pts.len());
    }

    #[test]
    fn noise_has_the_right_scale() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut pts = vec![Point3::origin(); 20000];
        add_noise(&mut pts, 0.001, &mut rng);
        let var =
            pts.iter().map(|p| p.coords.norm_squared()).sum::<f64>() / (3.0 * pts.len() as f64);
        assert!((var.sqrt() - 0.001).abs() < 0.00005, "{}", var.sqrt());
    }
}
