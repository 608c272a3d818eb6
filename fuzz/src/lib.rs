//! The harness shared by the fuzz targets: each target writes the fuzzer's bytes to files
//! in a per-process scratch directory (on tmpfs where there is one) and calls the same library
//! function that `viz`, `taxposed info` or `train --resume` calls on a user's file. A panic is a
//! crash; an `Err` is the expected answer to garbage.

pub use taxposed::packed_files::{pack, unpack};

use std::path::{Path, PathBuf};

/// A per-process scratch directory: `/dev/shm/taxposed-fuzz-PID` (tmpfs) where `/dev/shm`
/// exists, else the system temporary directory.
pub fn scratch() -> PathBuf {
    let base = Path::new("/dev/shm");
    let base = if base.is_dir() {
        base.to_path_buf()
    } else {
        std::env::temp_dir()
    };
    let dir = base.join(format!("taxposed-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("fuzz scratch directory");
    dir
}

/// Write `bytes` to `dir/name` and return the path.
pub fn put(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).expect("write fuzz input");
    p
}

/// Empty `dir` (between executions of a multi-file target).
pub fn clear(dir: &Path) {
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                std::fs::remove_dir_all(&p).ok();
            } else {
                std::fs::remove_file(&p).ok();
            }
        }
    }
}
