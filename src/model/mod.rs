//! TAX-PoseD in burn (model issue): encoder q(z|Y), prior p(z|X), decoder, Procrustes, losses.
