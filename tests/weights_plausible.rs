//! Weights that load but cannot be a trained network (a NaN, an infinity, a value past
//! `MAX_ABS_WEIGHT`) are refused with one line naming the file, by the library and by `viz`.

use burn::module::{Module, ModuleMapper, Param};
use burn::prelude::*;
use taxposed::infer::Predictor;
use taxposed::model::config::ModelConfig;
use taxposed::model::training::{save_weights, MAX_ABS_WEIGHT};

/// Fills the `nth` float parameter tensor with `value`.
struct Corrupt {
    nth: usize,
    seen: usize,
    value: f32,
}

impl ModuleMapper for Corrupt {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let hit = self.seen == self.nth;
        self.seen += 1;
        if !hit {
            return param;
        }
        let value = self.value;
        param.map(|t| t.mul_scalar(0.0).add_scalar(value))
    }
}

fn corrupted(value: f32, dir: &std::path::Path) -> std::path::PathBuf {
    let config = ModelConfig::tiny();
    let p = Predictor::from_config(&config, 3);
    let model = p.network().clone().map(&mut Corrupt {
        nth: 5,
        seen: 0,
        value,
    });
    let path = dir.join(format!("corrupt-{value}.bpk"));
    save_weights(&model, &config, &path).unwrap();
    path
}

#[test]
fn nan_infinite_and_huge_weights_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    for value in [f32::NAN, f32::INFINITY, 10.0 * MAX_ABS_WEIGHT] {
        let path = corrupted(value, dir.path());
        let Err(e) = Predictor::load(&path) else {
            panic!("corrupt weights ({value}) loaded");
        };
        let e = e.to_string();
        assert!(
            e.starts_with(&path.display().to_string()) && e.contains("implausible weights"),
            "{e}"
        );
    }
    // The same network unharmed loads.
    let config = ModelConfig::tiny();
    let good = dir.path().join("good.bpk");
    save_weights(Predictor::from_config(&config, 3).network(), &config, &good).unwrap();
    assert!(Predictor::load(&good).is_ok());
}

#[test]
fn viz_refuses_corrupt_weights_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = corrupted(f32::NAN, dir.path());
    let out = dir.path().join("out.rrd");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_viz"))
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/recordings/1rack.mcap"
        ))
        .arg("--weights")
        .arg(&path)
        .arg("--save")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("implausible weights") && err.contains(&path.display().to_string()),
        "{err}"
    );
    assert!(!out.exists());
}
