//! Geometry in f64 on nalgebra: pose errors, and (added by the model and sim work) weighted
//! Procrustes, farthest-point sampling, occlusion.

pub mod anchor_crop;
pub mod cloud_parts;
pub mod distinct;
pub mod farthest_point;
pub mod pose_error;
pub mod procrustes;
pub mod push_out;
