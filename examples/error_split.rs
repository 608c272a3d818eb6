//! Where the first sample's pose error lies, against the nearest target's peg: the turn about the
//! peg (the mug swung on it), the rest of the turn (tilt), and the centroid's offset along the peg
//! and across it. Also how far the observed cloud's centroid sits from the vertical plane through
//! the peg in the demo's own hanging pose (what a settle-by-gravity stage from the observation
//! would get wrong).
//!
//! `cargo run --release --example error_split -- RACKS EPISODES [SEED [SUBSETS]]` (test split,
//! arbitrary pose, shipped weights, K = 16 with the eval's seeds). With SUBSETS, also: each
//! scene predicted again from SUBSETS random 90% subsets of its observed clouds, and the error of
//! each subset's placement on the first sample's peg against the error of their mean rotation
//! (does averaging over resampled inputs remove error, or is it a bias of the scene?).

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use taxposed::geometry::pose_error::{displacement_m, pose_error};
use taxposed::infer::Predictor;
use taxposed::sim::episode_gen::episode_rng;
use taxposed::sim::scene::{Scene, HANG_GAP_M};
use taxposed::sim::{episode_with_mug, MugPose, Split};

/// The index of the pose in `poses` that puts the observed point `at_m` nearest to where `pose`
/// puts it ([`displacement_m`]); `None` when `poses` is empty.
fn nearest<'a>(
    poses: impl Iterator<Item = &'a Isometry3<f64>>,
    pose: &Isometry3<f64>,
    at_m: &Point3<f64>,
) -> Option<usize> {
    poses
        .map(|p| displacement_m(p, pose, at_m))
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

fn twist_deg(q: &UnitQuaternion<f64>, axis: &Vector3<f64>) -> f64 {
    let v = Vector3::new(q.i, q.j, q.k);
    let along = v.dot(axis);
    let mut a = 2.0 * along.atan2(q.w);
    if a > std::f64::consts::PI {
        a -= 2.0 * std::f64::consts::PI;
    }
    if a < -std::f64::consts::PI {
        a += 2.0 * std::f64::consts::PI;
    }
    a.to_degrees()
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let racks: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(2);
    let episodes: u64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(50);
    let seed0: u64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(1000);
    let subsets: Option<usize> = args.get(4).map(|s| s.parse()).transpose()?;
    let predictor = Predictor::load(&Predictor::default_weights())?;
    let mut rows = Vec::new();
    println!("seed  rot  twist  tilt  eps_t  eps_c  c_along  c_across  settle_bias_deg");
    for i in 0..episodes {
        let seed = seed0 + i;
        let ep = episode_with_mug(racks, seed, Split::Test, MugPose::Arbitrary, None)?;
        let mut rng = episode_rng(racks, seed, Split::Test);
        let scene = Scene::generate_with_mug(&mut rng, racks, None)?;
        let hangs = scene.hangs();
        let p = predictor.predict(&ep.observation, 16, seed)?;
        let t = p.samples[0].transform;
        let centroid = ep
            .observation
            .action
            .centroid_m()
            .ok_or_else(|| anyhow::anyhow!("{}: empty mug cloud", ep.name))?;
        let placed = t * centroid;
        let ti = nearest(ep.targets.iter().map(|g| &g.transform), &t, &centroid)
            .ok_or_else(|| anyhow::anyhow!("{}: no targets", ep.name))?;
        let target = &ep.targets[ti];
        let h = &hangs[ti];
        anyhow::ensure!(h.name == target.name, "{}: targets out of order", ep.name);
        // The observed pose implied by this scene; it must agree over every target.
        let world_from_obs = target.transform.inverse() * h.world_from_mug;
        let check = hangs[0].world_from_mug * world_from_obs.inverse();
        if (check.translation.vector - ep.targets[0].transform.translation.vector).norm() > 1e-6 {
            println!("{seed}: scene not the first attempt, skipped");
            continue;
        }
        let d = (h.world_from_mug.rotation * Vector3::y()).normalize();
        let q = t.rotation * target.transform.rotation.inverse();
        let rot = q.angle().to_degrees();
        let tw = twist_deg(&q, &d);
        let tilt =
            (UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(d), -tw.to_radians())
                * q)
                .angle()
                .to_degrees();
        let pe = pose_error(&t, &target.transform);
        let c_err = placed - target.transform * centroid;
        let along = c_err.dot(&d);
        let across = (c_err - d * along).norm();
        // Settle bias: in the target pose, the observed centroid against the vertical plane
        // through the peg axis.
        let placed_rack = &scene.racks[h.rack];
        let peg = &placed_rack.rack.pegs[h.peg];
        let axis_pt = h.world_from_mug * scene.mug.peg_axis_point_m(peg.radius_m, HANG_GAP_M);
        let c_t: Point3<f64> = target.transform * centroid;
        let rel = c_t - axis_pt;
        let rel_perp = rel - d * rel.dot(&d);
        let horiz = d.cross(&Vector3::z()).normalize();
        let bias = rel_perp
            .dot(&horiz)
            .atan2(-rel_perp.dot(&Vector3::z()))
            .to_degrees();
        println!(
            "{seed} {rot:5.1} {tw:6.1} {tilt:5.1} {:5.1} {:5.1} {:6.1} {:6.1} {bias:6.1}",
            pe.translation_m * 100.0,
            c_err.norm() * 100.0,
            along * 100.0,
            across * 100.0
        );
        rows.push([
            rot,
            tw.abs(),
            tilt,
            pe.translation_m * 100.0,
            c_err.norm() * 100.0,
            along.abs() * 100.0,
            across * 100.0,
            bias.abs(),
        ]);
    }
    if let Some(subsets) = subsets {
        subset_spread(&predictor, racks, episodes, seed0, subsets)?;
    }
    let n = rows.len() as f64;
    let mean = |k: usize| rows.iter().map(|r| r[k]).sum::<f64>() / n;
    println!(
        "mean over {n}: rot {:.2} |twist| {:.2} tilt {:.2} eps_t {:.2} cm eps_c {:.2} cm |along| {:.2} across {:.2} |settle bias| {:.2} deg",
        mean(0), mean(1), mean(2), mean(3), mean(4), mean(5), mean(6), mean(7)
    );
    Ok(())
}

/// The spread of the placement over resampled inputs: per scene, `subsets` predictions from
/// random 90% subsets of both clouds; on each, the sample nearest the full cloud's first
/// sample's target; their rotation errors, and the error of their mean rotation.
fn subset_spread(
    predictor: &Predictor,
    racks: usize,
    episodes: u64,
    seed0: u64,
    subsets: usize,
) -> anyhow::Result<()> {
    use rand::{Rng, SeedableRng};
    let (mut single, mut averaged, mut spread) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..episodes {
        let seed = seed0 + i;
        let ep = episode_with_mug(racks, seed, Split::Test, MugPose::Arbitrary, None)?;
        let centroid = ep
            .observation
            .action
            .centroid_m()
            .ok_or_else(|| anyhow::anyhow!("{}: empty mug cloud", ep.name))?;
        let full = predictor.predict(&ep.observation, 16, seed)?;
        let ti = nearest(
            ep.targets.iter().map(|g| &g.transform),
            &full.samples[0].transform,
            &centroid,
        )
        .ok_or_else(|| anyhow::anyhow!("{}: no targets", ep.name))?;
        let target = &ep.targets[ti];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0xabc);
        let mut vecs = Vec::new();
        for s in 0..subsets {
            let mut obs = ep.observation.clone();
            for cloud in [&mut obs.action, &mut obs.anchor] {
                cloud.points_m.retain(|_| rng.random::<f64>() < 0.9);
                cloud.colors = None;
            }
            let p = predictor.predict(&obs, 16, seed + 7919 * (s as u64 + 1))?;
            let Some(best) = nearest(
                p.samples.iter().map(|s| &s.transform),
                &target.transform,
                &centroid,
            )
            .map(|k| &p.samples[k]) else {
                continue;
            };
            let q = best.transform.rotation * target.transform.rotation.inverse();
            vecs.push(q.scaled_axis());
        }
        if vecs.is_empty() {
            continue;
        }
        let mean = vecs.iter().sum::<Vector3<f64>>() / vecs.len() as f64;
        let errs: Vec<f64> = vecs.iter().map(|v| v.norm().to_degrees()).collect();
        let sd = (vecs.iter().map(|v| (v - mean).norm_squared()).sum::<f64>() / vecs.len() as f64)
            .sqrt()
            .to_degrees();
        let mean_single = errs.iter().sum::<f64>() / errs.len() as f64;
        println!(
            "{seed} subsets: mean single {mean_single:.2} deg, of their mean rotation {:.2} deg, spread {sd:.2} deg",
            mean.norm().to_degrees()
        );
        single.push(mean_single);
        averaged.push(mean.norm().to_degrees());
        spread.push(sd);
    }
    let m = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    println!(
        "subsets over {} scenes: single {:.2} deg, mean rotation {:.2} deg, spread {:.2} deg",
        single.len(),
        m(&single),
        m(&averaged),
        m(&spread)
    );
    Ok(())
}
