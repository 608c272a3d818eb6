//! The procedural rack family, modelled on the NDF mug rack: a square base plate on the table,
//! a vertical post, and one or two pegs rising from the post.
//!
//! Rack frame: origin at the centre of the base's underside (on the table), +z up, the first
//! peg leaning out along +x. Metres, radians.

use nalgebra::{Point3, Unit, Vector3};
use rand::Rng;

use super::surface_mesh::{cuboid, cylinder, SurfaceMesh};
use super::SimError;

/// Base plate half side range (the plate is 10–12 cm square), metres.
pub const BASE_HALF_M: (f64, f64) = (0.05, 0.06);
/// Base plate thickness range, metres.
pub const BASE_THICKNESS_M: (f64, f64) = (0.010, 0.015);
/// Post radius range, metres.
pub const POST_RADIUS_M: (f64, f64) = (0.02, 0.03);
/// Post height range (table to top), metres.
pub const POST_HEIGHT_M: (f64, f64) = (0.25, 0.40);
/// Height of the first peg's root on the post axis, metres.
pub const PEG_HEIGHT_M: (f64, f64) = (0.13, 0.17);
/// Peg radius range, metres.
pub const PEG_RADIUS_M: (f64, f64) = (0.006, 0.0125);
/// Peg length range (beyond the post's surface), metres.
pub const PEG_LENGTH_M: (f64, f64) = (0.10, 0.15);
/// Peg elevation range above the horizontal, degrees.
pub const PEG_ELEVATION_DEG: (f64, f64) = (40.0, 60.0);
/// Height of a second peg above the first, metres.
pub const SECOND_PEG_RISE_M: (f64, f64) = (0.08, 0.12);
/// Probability of a second peg (where the post is tall enough).
pub const SECOND_PEG_PROBABILITY: f64 = 0.5;

const POST_SEGMENTS: usize = 24;
const PEG_SEGMENTS: usize = 16;

/// One peg's parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct PegParams {
    /// Height of the peg's root on the post axis above the table, metres.
    pub height_m: f64,
    /// Direction of the peg around the post (rack frame, from +x towards +y), radians.
    pub yaw_rad: f64,
    /// Elevation above the horizontal, radians.
    pub elevation_rad: f64,
    /// Peg radius, metres.
    pub radius_m: f64,
    /// Length beyond the post's surface, metres.
    pub length_m: f64,
}

/// The shape parameters of one rack.
#[derive(Clone, Debug, PartialEq)]
pub struct RackParams {
    /// Half side of the square base plate, metres.
    pub base_half_m: f64,
    /// Base plate thickness, metres.
    pub base_thickness_m: f64,
    /// Post radius, metres.
    pub post_radius_m: f64,
    /// Post height (table to top), metres.
    pub post_height_m: f64,
    /// One or two pegs.
    pub pegs: Vec<PegParams>,
}

fn uniform(rng: &mut impl Rng, (lo, hi): (f64, f64)) -> f64 {
    if hi <= lo {
        lo
    } else {
        rng.random_range(lo..hi)
    }
}

impl RackParams {
    /// Draws a rack within the documented ranges: one peg along +x, and with probability
    /// [`SECOND_PEG_PROBABILITY`] (where the post is tall enough) a second, higher peg on the
    /// opposite side.
    pub fn sample(rng: &mut impl Rng) -> Self {
        let post_height_m = uniform(rng, POST_HEIGHT_M);
        let h0 = uniform(rng, PEG_HEIGHT_M).min(post_height_m - 0.04);
        let mut pegs = vec![draw_peg(rng, h0, 0.0)];
        let lo = h0 + SECOND_PEG_RISE_M.0;
        let hi = (h0 + SECOND_PEG_RISE_M.1).min(post_height_m - 0.03);
        let want_second = rng.random_bool(SECOND_PEG_PROBABILITY);
        if want_second && hi > lo {
            let h1 = uniform(rng, (lo, hi));
            let yaw = std::f64::consts::PI + uniform(rng, (-0.25, 0.25));
            pegs.push(draw_peg(rng, h1, yaw));
        }
        Self {
            base_half_m: uniform(rng, BASE_HALF_M),
            base_thickness_m: uniform(rng, BASE_THICKNESS_M),
            post_radius_m: uniform(rng, POST_RADIUS_M),
            post_height_m,
            pegs,
        }
    }

    /// Checks the parameters describe a buildable rack.
    pub fn validate(&self) -> Result<(), SimError> {
        let sizes = [
            self.base_half_m,
            self.base_thickness_m,
            self.post_radius_m,
            self.post_height_m,
        ];
        if sizes.iter().any(|v| !v.is_finite() || *v <= 0.0) {
            return Err(SimError::InvalidParameter(format!(
                "rack sizes must be positive and finite: {self:?}"
            )));
        }
        if self.pegs.is_empty() {
            return Err(SimError::InvalidParameter(
                "a rack needs at least one peg".into(),
            ));
        }
        for (i, peg) in self.pegs.iter().enumerate() {
            let ok = peg.radius_m > 0.0
                && peg.length_m > 0.0
                && peg.height_m > self.base_thickness_m
                && peg.height_m < self.post_height_m
                && peg.elevation_rad.abs() < std::f64::consts::FRAC_PI_2
                && peg.yaw_rad.is_finite();
            if !ok {
                return Err(SimError::InvalidParameter(format!(
                    "rack peg {i} out of range: {peg:?} (post height {} m)",
                    self.post_height_m
                )));
            }
        }
        Ok(())
    }
}

fn draw_peg(rng: &mut impl Rng, height_m: f64, yaw_rad: f64) -> PegParams {
    PegParams {
        height_m,
        yaw_rad,
        elevation_rad: uniform(
            rng,
            (
                PEG_ELEVATION_DEG.0.to_radians(),
                PEG_ELEVATION_DEG.1.to_radians(),
            ),
        ),
        radius_m: uniform(rng, PEG_RADIUS_M),
        length_m: uniform(rng, PEG_LENGTH_M),
    }
}

/// A peg's geometry in the rack frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Peg {
    /// Root on the post axis (metres, rack frame).
    pub root_m: Point3<f64>,
    /// Unit direction out of the post, rising.
    pub direction: Unit<Vector3<f64>>,
    /// Radius, metres.
    pub radius_m: f64,
    /// Distance from the root to where the peg leaves the post's surface, metres.
    pub exit_m: f64,
    /// Length beyond the post's surface, metres.
    pub length_m: f64,
}

impl Peg {
    /// The point on the peg axis `along_m` beyond the post's surface (rack frame).
    pub fn axis_point_m(&self, along_m: f64) -> Point3<f64> {
        self.root_m + self.direction.into_inner() * (self.exit_m + along_m)
    }

    /// The tip of the peg's axis (rack frame).
    pub fn tip_m(&self) -> Point3<f64> {
        self.axis_point_m(self.length_m)
    }
}

/// One built rack.
#[derive(Clone, Debug)]
pub struct Rack {
    /// Shape parameters.
    pub params: RackParams,
    /// Pegs in the rack frame, in the order of `params.pegs`.
    pub pegs: Vec<Peg>,
    /// Closed convex components (base, post, pegs in order), rack frame.
    pub mesh: SurfaceMesh,
}

impl Rack {
    /// Builds the mesh and peg geometry.
    pub fn new(params: RackParams) -> Result<Self, SimError> {
        params.validate()?;
        let p = &params;
        let mut mesh = cuboid(
            Point3::new(-p.base_half_m, -p.base_half_m, 0.0),
            Point3::new(p.base_half_m, p.base_half_m, p.base_thickness_m),
        );
        mesh.append(&cylinder(
            Point3::new(0.0, 0.0, p.base_thickness_m * 0.5),
            Point3::new(0.0, 0.0, p.post_height_m),
            p.post_radius_m,
            POST_SEGMENTS,
        ));
        let mut pegs = Vec::new();
        for peg in &p.pegs {
            let (ce, se) = (peg.elevation_rad.cos(), peg.elevation_rad.sin());
            let direction = Unit::new_normalize(Vector3::new(
                ce * peg.yaw_rad.cos(),
                ce * peg.yaw_rad.sin(),
                se,
            ));
            let geometry = Peg {
                root_m: Point3::new(0.0, 0.0, peg.height_m),
                direction,
                radius_m: peg.radius_m,
                exit_m: p.post_radius_m / ce,
                length_m: peg.length_m,
            };
            mesh.append(&cylinder(
                geometry.root_m,
                geometry.tip_m(),
                peg.radius_m,
                PEG_SEGMENTS,
            ));
            pegs.push(geometry);
        }
        Ok(Self { params, pegs, mesh })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn sampled_racks_are_within_ranges() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut two = 0;
        for _ in 0..100 {
            let rack = Rack::new(RackParams::sample(&mut rng)).expect("valid rack");
            let p = &rack.params;
            assert!((0.25..=0.40).contains(&p.post_height_m));
            for peg in &rack.pegs {
                assert!((0.006..=0.0125).contains(&peg.radius_m));
                let e = peg.direction.z.asin().to_degrees();
                assert!((40.0..=60.0).contains(&e), "{e}");
                assert!(rack.pegs[0].tip_m().z < 0.17 + 0.15 + 0.03);
            }
            two += usize::from(rack.pegs.len() == 2);
            assert!(rack.mesh.signed_volume_m3() > 0.0);
        }
        assert!(two > 10 && two < 90, "{two} racks with two pegs");
    }
}
