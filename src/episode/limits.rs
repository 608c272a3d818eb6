//! What an accepted input may hold: the largest file, record, cloud and mesh, and the largest
//! coordinate. Past a limit a reader answers with one error line naming the file, before it
//! allocates for what the file claims. Within the limits every later stage (downsampling, the
//! model, Procrustes, the push, the oracle) works on bounded sizes and sane magnitudes, so it
//! finishes in bounded time.

use super::{Cloud, Episode, EpisodeError, EpisodeErrorKind};
use std::path::Path;

/// Largest episode or cloud file accepted, in bytes (2 GiB). MCAP and NPZ files are read into
/// memory whole.
pub const MAX_FILE_BYTES: u64 = 2 << 30;
/// Largest MCAP record or decompressed chunk accepted, in bytes (1 GiB): a bound on memory for
/// crafted lengths. A message is one record, so this is also the largest message.
pub const MAX_RECORD_BYTES: usize = 1 << 30;
/// Most points in one cloud (2²⁴ = 16,777,216; the model downsamples to a few hundred).
pub const MAX_CLOUD_POINTS: usize = 1 << 24;
/// Most vertices or triangles in one mesh part.
pub const MAX_MESH_ELEMENTS: usize = 1 << 22;
/// Largest absolute coordinate accepted, in metres (1 km). A tabletop scene spans metres; a
/// point at 10³⁸ m is a corrupt file, and would make the geometry downstream meaningless.
pub const MAX_COORDINATE_M: f32 = 1000.0;

/// Refuse `path` if it is larger than [`MAX_FILE_BYTES`] (from its metadata, before reading).
/// Returns its length in bytes.
pub fn check_file_size(path: &Path) -> Result<u64, EpisodeError> {
    let len = std::fs::metadata(path)
        .map_err(|e| EpisodeError::file(path, EpisodeErrorKind::Io(e)))?
        .len();
    if len > MAX_FILE_BYTES {
        return Err(EpisodeError::file(
            path,
            EpisodeErrorKind::OverLimit(format!(
                "the file is {len} bytes, more than the {MAX_FILE_BYTES} accepted"
            )),
        ));
    }
    Ok(len)
}

/// Refuse a cloud of `count` points, declared or decoded, past [`MAX_CLOUD_POINTS`].
pub fn check_point_count(count: usize) -> Result<(), EpisodeErrorKind> {
    if count > MAX_CLOUD_POINTS {
        return Err(EpisodeErrorKind::OverLimit(format!(
            "{count} points, more than the {MAX_CLOUD_POINTS} accepted in one cloud"
        )));
    }
    Ok(())
}

/// Refuse `cloud` of the file `path` if it has too many points or a coordinate past
/// [`MAX_COORDINATE_M`]; `what` names it in the error (a topic, array or PLY element).
pub fn check_cloud_of(path: &Path, what: &str, cloud: &Cloud) -> Result<(), EpisodeError> {
    check_cloud(cloud).map_err(|kind| EpisodeError::topic(path, what, kind))
}

fn check_cloud(cloud: &Cloud) -> Result<(), EpisodeErrorKind> {
    check_point_count(cloud.points_m.len())?;
    check_coordinates(&cloud.points_m, "point")
}

fn check_coordinates(
    points_m: &[nalgebra::Point3<f32>],
    what: &str,
) -> Result<(), EpisodeErrorKind> {
    if let Some(p) = points_m
        .iter()
        .find(|p| p.coords.iter().any(|c| c.abs() > MAX_COORDINATE_M))
    {
        return Err(EpisodeErrorKind::Implausible(format!(
            "a {what} at ({:.3e}, {:.3e}, {:.3e}) m, beyond the {MAX_COORDINATE_M} m accepted",
            p.x, p.y, p.z
        )));
    }
    Ok(())
}

/// Refuse an episode whose clouds, meshes or targets break a limit; the error names the file
/// and the cloud (`action`, `anchor`, `demo action`, `demo anchor`), mesh part or target.
pub fn check_episode(episode: &Episode) -> Result<(), EpisodeError> {
    let path = &episode.source;
    let named = |what: String| move |kind| EpisodeError::topic(path, what, kind);
    check_cloud(&episode.observation.action).map_err(named("action".into()))?;
    check_cloud(&episode.observation.anchor).map_err(named("anchor".into()))?;
    if let Some(demo) = &episode.demo {
        check_cloud(&demo.action).map_err(named("demo action".into()))?;
        check_cloud(&demo.anchor).map_err(named("demo anchor".into()))?;
    }
    for mesh in episode.meshes.action.iter().chain(&episode.meshes.anchor) {
        let what = format!("mesh {}", mesh.part);
        let elements = mesh.vertices_m.len().max(mesh.triangles.len());
        if elements > MAX_MESH_ELEMENTS {
            return Err(named(what)(EpisodeErrorKind::OverLimit(format!(
                "{elements} vertices or triangles, more than the {MAX_MESH_ELEMENTS} accepted"
            ))));
        }
        check_coordinates(&mesh.vertices_m, "vertex").map_err(named(what))?;
    }
    for target in &episode.targets {
        let t = target.transform.translation.vector;
        let finite = t.iter().all(|c| c.is_finite())
            && target
                .transform
                .rotation
                .coords
                .iter()
                .all(|c| c.is_finite());
        if !finite || t.iter().any(|c| c.abs() > 2.0 * MAX_COORDINATE_M as f64) {
            return Err(named(format!("target {}", target.name))(
                EpisodeErrorKind::Implausible(format!(
                    "a translation of ({:.3e}, {:.3e}, {:.3e}) m",
                    t.x, t.y, t.z
                )),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn coordinates_past_a_kilometre_are_refused_and_named() {
        let ok = Cloud::from_points(vec![Point3::new(999.0, -999.0, 0.5)]);
        assert!(check_cloud(&ok).is_ok());
        let far = Cloud::from_points(vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.0, 1e38, 0.0),
        ]);
        let e = check_cloud(&far).unwrap_err().to_string();
        assert!(e.contains("1.000e38") && e.contains("1000 m"), "{e}");
    }

    #[test]
    fn point_counts_past_the_limit_are_refused() {
        assert!(check_point_count(MAX_CLOUD_POINTS).is_ok());
        let e = check_point_count(MAX_CLOUD_POINTS + 1)
            .unwrap_err()
            .to_string();
        assert!(e.contains("16777217 points"), "{e}");
    }
}
