//! Farthest-point sampling: a well-spread subset of a cloud, deterministic and invariant to
//! rigid motions of the cloud (it only looks at distances).

use nalgebra::Point3;

/// Indices of `count` points of `points_m` chosen by farthest-point sampling.
///
/// The first point is the one farthest from the centroid (so the choice does not depend on the
/// cloud's pose or on point order, ties aside); each next point is the one farthest from all
/// chosen so far. When `count` exceeds the cloud, the FPS order is repeated cyclically, so the
/// result always has `count` entries (an empty cloud gives an empty result).
pub fn farthest_point_indices(points_m: &[Point3<f32>], count: usize) -> Vec<usize> {
    let mut chosen = farthest_point_order(points_m, count, |_, _| true);
    pad_cyclically(&mut chosen, count);
    chosen
}

/// Farthest-point sampling that stops at a spacing instead of a count: points are chosen in
/// FPS order while the next one lies at least `spacing_m` (metres) from all chosen so far, and
/// at least `min_count` and at most `max_count` are returned (padded cyclically, as
/// [`farthest_point_indices`], when the cloud has fewer than `min_count` points). The result is
/// a prefix of [`farthest_point_indices`]' order, so it is as invariant to rigid motions.
/// A cloud twice the size gets about twice the points: the density the network sees stays the
/// same.
pub fn farthest_point_indices_spaced(
    points_m: &[Point3<f32>],
    spacing_m: f32,
    min_count: usize,
    max_count: usize,
) -> Vec<usize> {
    let spacing_sq = spacing_m * spacing_m;
    let mut chosen = farthest_point_order(points_m, max_count, |taken, radius_sq| {
        taken < min_count || radius_sq >= spacing_sq
    });
    pad_cyclically(&mut chosen, min_count.min(max_count));
    chosen
}

/// The FPS radius after `count` points of `points_m`: the largest distance from any point of
/// the cloud to the nearest of the first `count` FPS points, metres (0 when they cover it).
/// [`farthest_point_indices_spaced`] with this as `spacing_m` picks about `count` points of
/// this cloud.
pub fn farthest_point_radius_m(points_m: &[Point3<f32>], count: usize) -> f32 {
    let mut radius_sq = 0.0f32;
    farthest_point_order(points_m, count.saturating_add(1), |taken, r_sq| {
        if taken == count {
            radius_sq = r_sq;
        }
        true
    });
    radius_sq.sqrt()
}

/// FPS order of up to `take` points; before each point after the first, `more(taken, r²)` is
/// asked with the number already taken and the squared distance of the candidate from them,
/// and the sampling stops when it answers false.
fn farthest_point_order(
    points_m: &[Point3<f32>],
    take: usize,
    mut more: impl FnMut(usize, f32) -> bool,
) -> Vec<usize> {
    let n = points_m.len();
    if n == 0 || take == 0 {
        return Vec::new();
    }
    let take = take.min(n);
    let mut centroid = [0.0f64; 3];
    for p in points_m {
        for (c, v) in centroid.iter_mut().zip([p.x, p.y, p.z]) {
            *c += v as f64;
        }
    }
    let centroid = centroid.map(|c| (c / n as f64) as f32);
    let sq = |p: &Point3<f32>, q: [f32; 3]| {
        let d = [p.x - q[0], p.y - q[1], p.z - q[2]];
        d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    };
    let mut first = 0;
    let mut best = f32::NEG_INFINITY;
    for (i, p) in points_m.iter().enumerate() {
        let d = sq(p, centroid);
        if d > best {
            best = d;
            first = i;
        }
    }
    let mut chosen = Vec::with_capacity(take);
    chosen.push(first);
    let mut min_sq = vec![f32::INFINITY; n];
    let mut last = first;
    while chosen.len() < take {
        let l = points_m[last];
        let lq = [l.x, l.y, l.z];
        let mut next = 0;
        let mut far = f32::NEG_INFINITY;
        for (i, p) in points_m.iter().enumerate() {
            let d = sq(p, lq);
            if d < min_sq[i] {
                min_sq[i] = d;
            }
            if min_sq[i] > far {
                far = min_sq[i];
                next = i;
            }
        }
        if !more(chosen.len(), far) {
            break;
        }
        chosen.push(next);
        last = next;
    }
    chosen
}

/// Repeat `chosen`'s order cyclically until it has `count` entries (nothing when empty).
fn pad_cyclically(chosen: &mut Vec<usize>, count: usize) {
    let mut i = 0;
    while !chosen.is_empty() && chosen.len() < count {
        chosen.push(chosen[i]);
        i += 1;
    }
}

/// FPS over a flat `[N, 3]` buffer (used inside the model); same rules as
/// [`farthest_point_indices`].
pub fn farthest_point_indices_flat(points_m: &[f32], count: usize) -> Vec<usize> {
    let pts: Vec<Point3<f32>> = points_m
        .chunks_exact(3)
        .map(|c| Point3::new(c[0], c[1], c[2]))
        .collect();
    farthest_point_indices(&pts, count)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn picks_distinct_spread_points_and_pads_cyclically() {
        let pts: Vec<Point3<f32>> = (0..10).map(|i| Point3::new(i as f32, 0.0, 0.0)).collect();
        let idx = farthest_point_indices(&pts, 3);
        assert_eq!(idx.len(), 3);
        // The two ends first (farthest from the centroid 4.5 is 0 or 9), then the middle.
        assert!(idx[..2].contains(&0) && idx[..2].contains(&9), "{idx:?}");
        assert!(idx[2] == 4 || idx[2] == 5, "{idx:?}");
        let padded = farthest_point_indices(&pts[..2], 5);
        assert_eq!(padded.len(), 5);
        assert_eq!(padded[2], padded[0]);
        assert!(farthest_point_indices(&[], 4).is_empty());
    }

    /// A pseudo-random cloud in a `size_m` cube (a fixed LCG, no ties).
    fn cloud(n: usize, size_m: f32, seed: u64) -> Vec<Point3<f32>> {
        let mut x = seed;
        let mut next = move || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 40) as f32 / (1u64 << 24) as f32 * size_m
        };
        (0..n)
            .map(|_| Point3::new(next(), next(), next()))
            .collect()
    }

    #[test]
    fn spaced_sampling_stops_at_the_spacing_and_covers_the_cloud() {
        let pts = cloud(2000, 0.3, 1);
        let spacing_m = 0.05;
        let idx = farthest_point_indices_spaced(&pts, spacing_m, 4, 1000);
        // A prefix of the FPS order.
        assert_eq!(idx, farthest_point_indices(&pts, idx.len()));
        // Chosen points are at least the spacing apart…
        for (a, &i) in idx.iter().enumerate() {
            for &j in &idx[..a] {
                assert!((pts[i] - pts[j]).norm() >= spacing_m * 0.999);
            }
        }
        // …and every point of the cloud is within the spacing of one of them.
        for p in &pts {
            let d = idx
                .iter()
                .map(|&i| (pts[i] - p).norm())
                .fold(f32::MAX, f32::min);
            assert!(d < spacing_m, "a point {d} m from every chosen one");
        }
        // The radius after that many points is below the spacing; one point fewer, not.
        assert!(farthest_point_radius_m(&pts, idx.len()) < spacing_m);
        assert!(farthest_point_radius_m(&pts, idx.len() - 1) >= spacing_m);
    }

    #[test]
    fn spaced_sampling_keeps_the_density_of_a_larger_cloud() {
        let one = cloud(1000, 0.2, 2);
        let mut two = one.clone();
        two.extend(
            cloud(1000, 0.2, 3)
                .iter()
                .map(|p| p + nalgebra::Vector3::new(1.0, 0.0, 0.0)),
        );
        let spacing_m = farthest_point_radius_m(&one, 96);
        let n_one = farthest_point_indices_spaced(&one, spacing_m, 1, 10_000).len();
        let n_two = farthest_point_indices_spaced(&two, spacing_m, 1, 10_000).len();
        assert!((90..=100).contains(&n_one), "{n_one}");
        assert!(
            (170..=210).contains(&n_two),
            "{n_two} points for twice the cloud"
        );
    }

    #[test]
    fn spaced_sampling_keeps_its_bounds_and_ignores_rigid_motions() {
        let pts = cloud(500, 0.3, 4);
        assert_eq!(farthest_point_indices_spaced(&pts, 10.0, 24, 100).len(), 24);
        assert_eq!(
            farthest_point_indices_spaced(&pts, 1e-6, 24, 100).len(),
            100
        );
        assert_eq!(
            farthest_point_indices_spaced(&pts[..3], 1e-6, 8, 100).len(),
            8
        );
        assert!(farthest_point_indices_spaced(&[], 0.01, 8, 100).is_empty());
        let motion = nalgebra::Isometry3::new(
            nalgebra::Vector3::new(0.4, -1.2, 0.3),
            nalgebra::Vector3::new(0.3, -0.7, 1.1),
        );
        let moved: Vec<Point3<f32>> = pts.iter().map(|p| motion * p).collect();
        assert_eq!(
            farthest_point_indices_spaced(&pts, 0.04, 8, 400),
            farthest_point_indices_spaced(&moved, 0.04, 8, 400)
        );
    }
}
