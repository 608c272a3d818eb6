//! `viz EPISODE… --save out.rrd` (viz issue): thin; argument parsing in `args.rs`.

use std::process::ExitCode;

fn main() -> ExitCode {
    eprintln!("viz: not implemented yet");
    ExitCode::FAILURE
}
