//! Deterministic parameter initialisation from a seed, drawn on the host so it does not depend
//! on the backend's global random state (which other threads may be using).
//!
//! Same distributions as burn's defaults: Linear weight `[d_in, d_out]` and bias
//! `U(−1/√d_in, 1/√d_in)`; norm scales and shifts keep their ones and zeros. Inside a Vector
//! Neurons embedding (a module named `vn_*`) the weights are `U(−√3/√d_in, √3/√d_in)`, of
//! standard deviation 1/√d_in: those layers have no bias and no normalisation, and the
//! narrower draw shrinks their features layer by layer.

use burn::module::{ModuleMapper, Param};
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

struct HostInit {
    rng: ChaCha8Rng,
    path: Vec<String>,
    fan_in: usize,
}

impl ModuleMapper for HostInit {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let name = self.path.last().cloned().unwrap_or_default();
        let widen = if self.path.iter().any(|p| p.starts_with("vn_")) {
            3f64.sqrt()
        } else {
            1.0
        };
        param.map(|t| {
            let dims = t.dims();
            let bound = match (D, name.as_str()) {
                (2, _) => {
                    self.fan_in = dims[0].max(1);
                    Some(widen / (self.fan_in as f64).sqrt())
                }
                (1, "bias") => Some(1.0 / (self.fan_in.max(1) as f64).sqrt()),
                _ => None,
            };
            let Some(bound) = bound else { return t };
            let count: usize = dims.iter().product();
            let vals: Vec<f32> = (0..count)
                .map(|_| self.rng.random_range(-bound..bound) as f32)
                .collect();
            let fresh = Tensor::<D>::from_data(TensorData::new(vals, dims), &t.device());
            if t.is_require_grad() {
                fresh.require_grad()
            } else {
                fresh
            }
        })
    }
}

/// Re-draw every Linear weight and bias of `module` from `seed`.
pub fn seeded<M: Module>(module: M, seed: u64) -> M {
    module.map(&mut HostInit {
        rng: ChaCha8Rng::seed_from_u64(seed),
        path: Vec::new(),
        fan_in: 1,
    })
}
