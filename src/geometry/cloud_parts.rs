//! The parts of a point cloud: the groups of points linked by chains of neighbours closer than
//! a gap (single linkage). On a multi-rack anchor each rack is a part, found from the cloud
//! alone, with no labels: it depends only on distances between points, so it is unchanged by
//! any rigid motion of the cloud.

use nalgebra::Point3;

/// How many median nearest-neighbour distances make the linking gap of [`parts`]. The
/// model's anchor is farthest-point sampled to a spacing, so neighbours on one surface are about
/// one spacing apart, while the racks of our scenes stand apart by their padded keep-out boxes.
/// Measured on the validation scenes (seed 2000, 60 per rack count, the shipped `cpu-equi`
/// anchors): at 2 the parts are the racks in all 180 scenes; at 1.5, 5 / 27 / 35 of the 1 / 2 /
/// 3-rack scenes split a rack, and at 2.5 one 2-rack scene joins its two racks.
pub const PART_GAP_MEDIAN_NN: f32 = 2.0;

/// The part of every point of `points_m` (`[N]` points, any frame, metres): `part[i]` is the
/// part of point i. Points closer than `gap_m` are in one part, and so are chains of them.
/// Parts are numbered by their lowest point index (part 0 holds point 0), so the labelling
/// depends only on the point order and the distances. Quadratic in N (meant for the few
/// hundred points the model sees).
pub fn parts_of(points_m: &[Point3<f32>], gap_m: f32) -> Vec<usize> {
    let n = points_m.len();
    let mut root: Vec<usize> = (0..n).collect();
    fn find(root: &mut [usize], mut i: usize) -> usize {
        while root[i] != i {
            root[i] = root[root[i]];
            i = root[i];
        }
        i
    }
    let gap_sq = gap_m * gap_m;
    for i in 0..n {
        for j in i + 1..n {
            if (points_m[i] - points_m[j]).norm_squared() < gap_sq {
                let (a, b) = (find(&mut root, i), find(&mut root, j));
                // The lower index is the root, so a part's root is its lowest point.
                if a != b {
                    root[a.max(b)] = a.min(b);
                }
            }
        }
    }
    let mut label_of_root = vec![usize::MAX; n];
    let mut next = 0;
    (0..n)
        .map(|i| {
            let r = find(&mut root, i);
            if label_of_root[r] == usize::MAX {
                label_of_root[r] = next;
                next += 1;
            }
            label_of_root[r]
        })
        .collect()
}

/// The median distance from a point of `points_m` (`[N]`, metres) to its nearest other point;
/// 0 for fewer than two points. Quadratic in N.
pub fn median_nearest_m(points_m: &[Point3<f32>]) -> f32 {
    if points_m.len() < 2 {
        return 0.0;
    }
    let mut nearest: Vec<f32> = points_m
        .iter()
        .enumerate()
        .map(|(i, p)| {
            points_m
                .iter()
                .enumerate()
                .filter(|&(j, _)| j != i)
                .map(|(_, q)| (p - q).norm_squared())
                .fold(f32::INFINITY, f32::min)
                .sqrt()
        })
        .collect();
    nearest.sort_by(f32::total_cmp);
    nearest[nearest.len() / 2]
}

/// [`parts_of`] at the default gap: [`PART_GAP_MEDIAN_NN`] times the cloud's
/// [`median_nearest_m`].
pub fn parts(points_m: &[Point3<f32>]) -> Vec<usize> {
    parts_of(points_m, PART_GAP_MEDIAN_NN * median_nearest_m(points_m))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Vector3};

    /// A row of `n` points 1 cm apart along x, starting at `start`.
    fn row(start: [f32; 3], n: usize) -> Vec<Point3<f32>> {
        (0..n)
            .map(|i| Point3::new(start[0] + 0.01 * i as f32, start[1], start[2]))
            .collect()
    }

    #[test]
    fn separated_rows_are_parts_numbered_by_their_lowest_point() {
        // Two rows 20 cm apart, interleaved in the point order; the second row's first point
        // comes first.
        let a = row([0.0, 0.0, 0.0], 10);
        let b = row([0.0, 0.2, 0.0], 10);
        let mut points = Vec::new();
        for i in 0..10 {
            points.push(b[i]);
            points.push(a[i]);
        }
        let part = parts(&points);
        for (i, &p) in part.iter().enumerate() {
            assert_eq!(p, i % 2, "point {i}");
        }
        // A gap wider than the rows' distance joins them.
        assert!(parts_of(&points, 0.25).iter().all(|&p| p == 0));
        // A gap narrower than the spacing splits every point.
        let alone = parts_of(&points, 0.005);
        assert_eq!(alone, (0..20).collect::<Vec<_>>());
    }

    #[test]
    fn a_chain_links_its_ends() {
        // The ends are 9 cm apart, each link 1 cm: one part at a 1.5 cm gap.
        let points = row([0.0, 0.0, 0.0], 10);
        assert!(parts_of(&points, 0.015).iter().all(|&p| p == 0));
        assert!((median_nearest_m(&points) - 0.01).abs() < 1e-6);
    }

    #[test]
    fn parts_are_unchanged_by_a_rigid_motion() {
        let mut points = row([0.0, 0.0, 0.0], 8);
        points.extend(row([0.3, 0.1, 0.0], 5));
        points.extend(row([-0.2, 0.4, 0.1], 6));
        let moved_from_points =
            Isometry3::new(Vector3::new(0.4, -1.0, 2.0), Vector3::new(0.3, 1.1, -0.7));
        let moved: Vec<Point3<f32>> = points
            .iter()
            .map(|p| moved_from_points.cast::<f32>() * p)
            .collect();
        let part = parts(&points);
        assert_eq!(part, parts(&moved));
        assert_eq!(part.iter().max(), Some(&2));
    }

    #[test]
    fn few_points() {
        assert!(parts(&[]).is_empty());
        assert_eq!(parts(&[Point3::origin()]), vec![0]);
        assert_eq!(median_nearest_m(&[Point3::origin()]), 0.0);
    }
}
