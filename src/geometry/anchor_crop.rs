//! The local crop of the refinement stage: the anchor points near a placed action cloud.
//!
//! A point of the anchor is kept when some placed action point lies within the radius. The
//! test depends only on distances between the two clouds, so the crop of a rigidly moved scene
//! is the moved crop: the refinement stays SE(3) equivariant to motions of the whole scene.

use nalgebra::Point3;

/// Indices into `anchor_m` of the points closer than `radius_m` to at least one point of
/// `placed_action_m`, in increasing order (world frame, metres). Empty when either cloud is
/// empty or the radius is not positive; non-finite points are never kept.
pub fn crop_near(
    anchor_m: &[Point3<f64>],
    placed_action_m: &[Point3<f64>],
    radius_m: f64,
) -> Vec<usize> {
    if radius_m.is_nan() || radius_m <= 0.0 || placed_action_m.is_empty() {
        return Vec::new();
    }
    let r2 = radius_m * radius_m;
    // A box test first: most anchor points of a multi-rack scene are far from the mug.
    let (mut lo, mut hi) = (
        Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY),
        Point3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY),
    );
    for p in placed_action_m {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let in_box =
        |q: &Point3<f64>| (0..3).all(|k| q[k] >= lo[k] - radius_m && q[k] <= hi[k] + radius_m);
    anchor_m
        .iter()
        .enumerate()
        .filter(|(_, q)| in_box(q) && placed_action_m.iter().any(|p| (p - *q).norm_squared() < r2))
        .map(|(i, _)| i)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

    #[test]
    fn keeps_exactly_the_points_within_the_radius() {
        let action = [Point3::new(0.0, 0.0, 0.0), Point3::new(0.1, 0.0, 0.0)];
        let anchor = [
            Point3::new(0.0, 0.029, 0.0),  // 2.9 cm from the first: kept
            Point3::new(0.05, 0.0, 0.0),   // 5 cm from both: dropped
            Point3::new(0.12, 0.0, 0.0),   // 2 cm from the second: kept
            Point3::new(0.0, 0.0, -0.031), // 3.1 cm: dropped
            Point3::new(f64::NAN, 0.0, 0.0),
        ];
        assert_eq!(crop_near(&anchor, &action, 0.03), vec![0, 2]);
        assert!(crop_near(&anchor, &[], 0.03).is_empty());
        assert!(crop_near(&anchor, &action, 0.0).is_empty());
        assert!(crop_near(&anchor, &action, f64::NAN).is_empty());
    }

    #[test]
    fn the_crop_moves_with_the_scene() {
        let action: Vec<Point3<f64>> = (0..20)
            .map(|i| Point3::new(0.01 * i as f64, 0.02 * (i % 3) as f64, 0.0))
            .collect();
        let anchor: Vec<Point3<f64>> = (0..200)
            .map(|i| {
                let t = i as f64 * 0.37;
                Point3::new(0.3 * t.sin(), 0.2 * (1.3 * t).cos(), 0.1 * (0.7 * t).sin())
            })
            .collect();
        let g = Isometry3::from_parts(
            Translation3::new(0.4, -1.2, 0.3),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -1.1, 2.0)),
        );
        let moved = |c: &[Point3<f64>]| c.iter().map(|p| g * p).collect::<Vec<_>>();
        let a = crop_near(&anchor, &action, 0.05);
        assert!(!a.is_empty() && a.len() < anchor.len());
        assert_eq!(a, crop_near(&moved(&anchor), &moved(&action), 0.05));
    }
}
