//! TAX-PoseD in burn: encoder q(z|Y), prior p(z|X), latent-conditioned TAX-Pose decoder,
//! differentiable Procrustes, losses, and the training step.
//!
//! Tensor shapes: `B` batch, `N` action points, `M` anchor points, `W` width; points are metres
//! in the frame the caller gives (the [`crate::infer::Predictor`] centres the observation).

pub mod attention_core;
pub mod config;
pub mod decoder;
pub mod dgcnn;
pub mod distance;
pub mod encoder;
pub mod error;
pub mod fast_exp;
pub mod gumbel;
pub mod init;
pub mod knn;
pub mod lanes;
pub mod layer_norm_rows;
pub mod layers;
pub mod losses;
pub mod matmul;
pub mod network;
pub mod on_pool;
pub mod prior;
pub mod procrustes;
pub mod sharded;
pub mod systematic;
#[cfg(test)]
pub mod test_tensors;
pub mod training;
pub mod transformer;
pub mod vector_neurons;
pub mod vn_edge_mean;
pub mod vn_embedding;
pub mod vn_leaky_rows;

pub use config::{ModelConfig, Variant};
pub use error::ModelError;
pub use network::TaxPoseD;
