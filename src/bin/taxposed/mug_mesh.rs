//! `--mug-mesh` / `--mug-scale`, shared by `gen` and `eval`: a mug mesh in every scene in place
//! of the procedural family.

use std::path::PathBuf;

use anyhow::Context as _;
use taxposed::sim::mug::Mug;

/// The mesh-mug flags (as typed).
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct MugMeshArgs {
    /// A mug mesh (Wavefront OBJ, e.g. a real mug's) to use in every scene instead of the
    /// procedural mugs; its handle's opening is measured from the mesh.
    #[arg(long)]
    pub mug_mesh: Option<PathBuf>,
    /// Metres per unit of the `--mug-mesh` file (OBJ has no units): 0.001 for millimetres.
    #[arg(
        long,
        default_value_t = 1.0,
        requires = "mug_mesh",
        allow_negative_numbers = true
    )]
    pub mug_scale: f64,
}

impl MugMeshArgs {
    /// The mesh mug (`None` without `--mug-mesh`); one line naming the file on a bad mesh.
    pub fn load(&self) -> anyhow::Result<Option<Mug>> {
        self.mug_mesh
            .as_ref()
            .map(|path| Mug::from_obj_file(path, self.mug_scale).context("--mug-mesh"))
            .transpose()
    }
}
