//! The distinct entries of a list, by exact equality: equal latent draws decode to equal poses,
//! and equal placements get equal physics verdicts, so each distinct one is computed once.

use nalgebra::Isometry3;

/// The distinct values of `keys`: `row_of[k]` is the position of `keys[k]` among the distinct
/// ones, and `distinct[r]` the index of the first key equal to distinct value r (increasing).
/// Quadratic in the number of distinct values (meant for K ≈ 16 samples).
pub fn distinct<T: PartialEq>(keys: &[T]) -> (Vec<usize>, Vec<usize>) {
    let mut distinct: Vec<usize> = Vec::new();
    let row_of = keys
        .iter()
        .enumerate()
        .map(
            |(k, key)| match distinct.iter().position(|&r| keys[r] == *key) {
                Some(row) => row,
                None => {
                    distinct.push(k);
                    distinct.len() - 1
                }
            },
        )
        .collect();
    (row_of, distinct)
}

/// The distinct poses of `poses`, bit for bit (rotation quaternion and translation), as
/// [`distinct`].
pub fn distinct_poses(poses: &[Isometry3<f64>]) -> (Vec<usize>, Vec<usize>) {
    let bits = |t: &Isometry3<f64>| -> [u64; 7] {
        let q = t.rotation.coords;
        let v = t.translation.vector;
        [q.x, q.y, q.z, q.w, v.x, v.y, v.z].map(f64::to_bits)
    };
    distinct(&poses.iter().map(bits).collect::<Vec<_>>())
}

/// `compute` run on the distinct poses of `poses` only (as [`distinct_poses`], first appearance
/// first; it must return one value per pose it is given), each pose getting its distinct pose's
/// value, in order.
pub fn on_distinct_poses<T: Clone>(
    poses: &[Isometry3<f64>],
    compute: impl FnOnce(&[Isometry3<f64>]) -> Vec<T>,
) -> Vec<T> {
    let (row_of, firsts) = distinct_poses(poses);
    let distinct: Vec<Isometry3<f64>> = firsts.iter().map(|&k| poses[k]).collect();
    let values = compute(&distinct);
    row_of.iter().map(|&r| values[r].clone()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_poses_share_a_row_and_near_ones_do_not() {
        let a = Isometry3::translation(0.1, 0.2, 0.3);
        let b = Isometry3::rotation(nalgebra::Vector3::new(0.0, 0.0, 0.5));
        let near_a = Isometry3::translation(0.1, 0.2, 0.3 + 1e-15);
        let (row_of, firsts) = distinct_poses(&[a, b, a, near_a, b]);
        assert_eq!(row_of, vec![0, 1, 0, 2, 1]);
        assert_eq!(firsts, vec![0, 1, 3]);
        assert_eq!(distinct_poses(&[]), (vec![], vec![]));
        assert_eq!(
            distinct(&[(3, 1), (3, 2), (3, 1)]),
            (vec![0, 1, 0], vec![0, 1])
        );
        let mut seen = 0;
        let values = on_distinct_poses(&[a, b, a, near_a, b], |d| {
            seen = d.len();
            d.iter().map(|t| t.translation.vector.z).collect()
        });
        assert_eq!(seen, 3);
        assert_eq!(values, vec![0.3, 0.0, 0.3, 0.3 + 1e-15, 0.0]);
    }
}
