//! Weighted Procrustes (Kabsch) in f64: the rotation from a cross-covariance with the reflection
//! fix, its exact Jacobian, and the TAX-Pose "dual flow" fit. The differentiable version inside
//! the network (`model::procrustes`) calls these on the host.

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};

/// The proper rotation `R` maximising `Σ w qᵢᵀ R pᵢ` for the cross-covariance
/// `H = Σ w (pᵢ − p̄)(qᵢ − q̄)ᵀ` (`[3, 3]`, source in rows, target in columns).
///
/// With `H = U Σ Vᵀ`, `R = V diag(1, 1, det(V Uᵀ)) Uᵀ`, so a reflected set of correspondences
/// still gives `det R = +1`.
pub fn rotation_from_covariance(h: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Matrix3::identity();
    };
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let d = if d == 0.0 { 1.0 } else { d };
    v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose()
}

/// `J[r][c] = ∂R[r] / ∂H[c]` for [`rotation_from_covariance`], both matrices flattened
/// row-major (`R[i][j]` at `3i + j`).
///
/// At the optimum `S = R H` is symmetric. Perturbing `H` by `dH` moves `R` by `dR = [ω]× R`
/// with `(tr(S) I − S) ω = vee((R dH)ᵀ − R dH)`. Where that system is singular (two singular
/// values cancel, the fit is not unique) the Jacobian is set to zero.
pub fn rotation_jacobian(h: &Matrix3<f64>) -> [[f64; 9]; 9] {
    let r = rotation_from_covariance(h);
    let s = r * h;
    let m = Matrix3::identity() * s.trace() - s;
    let mut jac = [[0.0; 9]; 9];
    let scale = h.norm().max(1e-30);
    if m.determinant().abs() < 1e-12 * scale * scale * scale {
        return jac;
    }
    let Some(m_inv) = m.try_inverse() else {
        return jac;
    };
    for c in 0..9 {
        let mut e = Matrix3::zeros();
        e[(c / 3, c % 3)] = 1.0;
        let x = r * e;
        let a = x.transpose() - x;
        let rhs = Vector3::new(a[(2, 1)], a[(0, 2)], a[(1, 0)]);
        let w = m_inv * rhs;
        let dr = w.cross_matrix() * r;
        for (row, jrow) in jac.iter_mut().enumerate() {
            jrow[c] = dr[(row / 3, row % 3)];
        }
    }
    jac
}

/// The weighted centroid `Σ wᵢ pᵢ / Σ wᵢ`.
fn weighted_mean(points: &[Point3<f64>], weights: &[f64]) -> Vector3<f64> {
    let total: f64 = weights.iter().sum();
    let mut acc = Vector3::zeros();
    for (p, w) in points.iter().zip(weights) {
        acc += p.coords * *w;
    }
    acc / total.max(f64::MIN_POSITIVE)
}

/// `Σ wᵢ (pᵢ − p̄)(qᵢ − q̄)ᵀ / Σ wᵢ` and the two centroids.
fn covariance(
    src: &[Point3<f64>],
    tgt: &[Point3<f64>],
    weights: &[f64],
) -> (Matrix3<f64>, Vector3<f64>, Vector3<f64>) {
    let ps = weighted_mean(src, weights);
    let pt = weighted_mean(tgt, weights);
    let total: f64 = weights.iter().sum::<f64>().max(f64::MIN_POSITIVE);
    let mut h = Matrix3::zeros();
    for ((p, q), w) in src.iter().zip(tgt).zip(weights) {
        h += (p.coords - ps) * (q.coords - pt).transpose() * (*w / total);
    }
    (h, ps, pt)
}

fn isometry(r: Matrix3<f64>, t: Vector3<f64>) -> Isometry3<f64> {
    let rot = UnitQuaternion::from_matrix(&r);
    Isometry3::from_parts(Translation3::from(t), rot)
}

/// Weighted Kabsch: the rigid `T` minimising `Σ wᵢ ‖T pᵢ − qᵢ‖²` (`src`, `tgt`: `[N, 3]`,
/// `weights`: `[N]`, non-negative, not all zero). Always a proper rotation.
pub fn weighted_kabsch(
    src: &[Point3<f64>],
    tgt: &[Point3<f64>],
    weights: &[f64],
) -> Isometry3<f64> {
    let (h, ps, pt) = covariance(src, tgt, weights);
    let r = rotation_from_covariance(&h);
    isometry(r, pt - r * ps)
}

/// TAX-Pose's "dual flow" fit: one rotation from the summed covariances of the action pairs
/// `action_src → action_tgt` (weights `w_action`, normalised) and the anchor pairs
/// `anchor_src → anchor_tgt` (weights `w_anchor`), and the translation as the point-count
/// weighted average of the two sets' estimates `q̄ − R p̄`.
pub fn dual_flow_procrustes(
    action_src: &[Point3<f64>],
    action_tgt: &[Point3<f64>],
    w_action: &[f64],
    anchor_src: &[Point3<f64>],
    anchor_tgt: &[Point3<f64>],
    w_anchor: &[f64],
) -> Isometry3<f64> {
    let (ha, psa, pta) = covariance(action_src, action_tgt, w_action);
    let (hb, psb, ptb) = covariance(anchor_src, anchor_tgt, w_anchor);
    let r = rotation_from_covariance(&(ha + hb));
    let (na, nb) = (action_src.len() as f64, anchor_src.len() as f64);
    let t = ((pta - r * psa) * na + (ptb - r * psb) * nb) / (na + nb);
    isometry(r, t)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(n: usize, seed: u64) -> Vec<Point3<f64>> {
        let mut s = seed;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        (0..n)
            .map(|_| Point3::new(next(), next(), next()))
            .collect()
    }

    fn known() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.3, -0.2, 0.5),
            UnitQuaternion::from_euler_angles(0.4, -1.1, 2.0),
        )
    }

    #[test]
    fn recovers_a_known_transform_also_with_zero_weights() {
        let src = cloud(50, 1);
        let t = known();
        let tgt: Vec<_> = src.iter().map(|p| t * p).collect();
        let est = weighted_kabsch(&src, &tgt, &vec![1.0; 50]);
        assert!((est.to_homogeneous() - t.to_homogeneous()).norm() < 1e-9);
        // Half the points at weight 0, and those corrupted: still exact.
        let mut tgt_bad = tgt.clone();
        let mut w = vec![1.0; 50];
        for i in 0..25 {
            w[2 * i] = 0.0;
            tgt_bad[2 * i] = Point3::new(9.0, 9.0, 9.0);
        }
        let est = weighted_kabsch(&src, &tgt_bad, &w);
        assert!((est.to_homogeneous() - t.to_homogeneous()).norm() < 1e-9);
    }

    #[test]
    fn reflected_correspondences_give_a_proper_rotation() {
        let src = cloud(40, 2);
        let tgt: Vec<_> = src.iter().map(|p| Point3::new(-p.x, p.y, p.z)).collect();
        let (h, _, _) = covariance(&src, &tgt, &vec![1.0; 40]);
        let r = rotation_from_covariance(&h);
        assert!(
            (r.determinant() - 1.0).abs() < 1e-9,
            "det {}",
            r.determinant()
        );
        assert!((r * r.transpose() - Matrix3::identity()).norm() < 1e-9);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let src = cloud(30, 3);
        let t = known();
        let tgt: Vec<_> = src
            .iter()
            .zip(cloud(30, 4))
            .map(|(p, n)| t * p + n.coords * 0.05)
            .collect();
        let (h, _, _) = covariance(&src, &tgt, &vec![1.0; 30]);
        let jac = rotation_jacobian(&h);
        let eps = 1e-6;
        for c in 0..9 {
            let mut hp = h;
            let mut hm = h;
            hp[(c / 3, c % 3)] += eps;
            hm[(c / 3, c % 3)] -= eps;
            let d = (rotation_from_covariance(&hp) - rotation_from_covariance(&hm)) / (2.0 * eps);
            for r in 0..9 {
                let fd = d[(r / 3, r % 3)];
                assert!(
                    (fd - jac[r][c]).abs() < 1e-5 * (1.0 + fd.abs()),
                    "J[{r}][{c}] {} vs fd {fd}",
                    jac[r][c]
                );
            }
        }
    }
}
