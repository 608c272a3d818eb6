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
    let n = points_m.len();
    if n == 0 || count == 0 {
        return Vec::new();
    }
    let take = count.min(n);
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
    let mut chosen = Vec::with_capacity(count);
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
        chosen.push(next);
        last = next;
    }
    let mut i = 0;
    while chosen.len() < count {
        chosen.push(chosen[i]);
        i += 1;
    }
    chosen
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
}
