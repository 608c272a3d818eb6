//! `viz --serve` end to end: the real binary serves a sim episode, a real headless Chromium
//! (software WebGL) opens the printed URL, and its screenshot must show the scene. The same
//! check on the same viewer pointed at a gRPC port where nothing serves must fail.
//!
//! Without Chromium the browser test reports that it was skipped, unless
//! `TAXPOSED_REQUIRE_BROWSER=1` (CI sets it), where a missing browser fails it.
//! `TAXPOSED_SERVE_SHOTS=DIR` keeps the screenshots.

mod browser_support;
mod viz_support;

use browser_support::{find_chromium, Browser, Shot};
use std::io::{BufRead as _, BufReader};
use std::net::TcpListener;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A port that was free a moment ago.
fn free_port() -> u16 {
    TcpListener::bind(("127.0.0.1", 0))
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A `viz --serve` process; stopped by its PID (SIGTERM, then SIGKILL) on drop.
struct Server {
    child: Child,
    exited: bool,
}

impl Server {
    /// SIGTERM, and wait up to `limit` for a clean exit; the exit status if it came.
    fn terminate(&mut self, limit: Duration) -> Option<std::process::ExitStatus> {
        if let Ok(Some(status)) = self.child.try_wait() {
            self.exited = true;
            return Some(status);
        }
        Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .ok();
        let start = Instant::now();
        while start.elapsed() < limit {
            if let Ok(Some(status)) = self.child.try_wait() {
                self.exited = true;
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if !self.exited && self.terminate(Duration::from_secs(5)).is_none() {
            self.child.kill().ok();
            self.child.wait().ok();
        }
    }
}

/// Start `viz EPISODE --serve …` and wait (≤ 120 s) for the URL it prints on stdout.
fn serve(args: &[&str], weights: &std::path::Path) -> (Server, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_viz"))
        .args(args)
        .arg("--weights")
        .arg(weights)
        .env_remove("RERUN")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start viz --serve");
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        BufReader::new(stdout).read_line(&mut line).ok();
        tx.send(line).ok();
    });
    let server = Server {
        child,
        exited: false,
    };
    let url = rx
        .recv_timeout(Duration::from_secs(120))
        .expect("viz --serve printed no URL within 120 s");
    (server, url.trim().to_owned())
}

/// The check: the screenshot shows a rendered 3-D scene, not the loading screen, the welcome
/// screen or a blank page. Measured at 1600×1000 on SwiftShader (Chromium 156): the loaded
/// scene 0.0197 colourful share and 74 colours; the welcome screen a viewer without data
/// shows 0.0034 and 12–14; the blank page before the wasm starts 0 and 1. The thresholds sit
/// about 3× above the welcome screen.
fn shows_scene(shot: &Shot) -> bool {
    shot.colourful_share() >= SCENE_MIN_COLOURFUL && shot.distinct_colours() >= SCENE_MIN_COLOURS
}

/// Share of strongly coloured pixels the scene reaches at least.
const SCENE_MIN_COLOURFUL: f64 = 0.01;
/// Distinct quantised colours the scene reaches at least.
const SCENE_MIN_COLOURS: usize = 40;

/// Open `url` and take a screenshot every second until `shows_scene` holds or `limit` passes.
/// Returns whether it held, the seconds it took, and the last screenshot.
fn watch(browser: &mut Browser, url: &str, limit: Duration, tag: &str) -> (bool, f64, Vec<u8>) {
    browser.navigate(url);
    let start = Instant::now();
    let keep = std::env::var_os("TAXPOSED_SERVE_SHOTS").map(PathBuf::from);
    let mut i = 0;
    loop {
        std::thread::sleep(Duration::from_secs(1));
        let (png_bytes, shot) = browser.screenshot();
        let secs = start.elapsed().as_secs_f64();
        eprintln!(
            "{tag} {secs:5.1} s: colourful {:.4}, colours {}",
            shot.colourful_share(),
            shot.distinct_colours()
        );
        if let Some(dir) = &keep {
            std::fs::create_dir_all(dir).unwrap();
            std::fs::write(dir.join(format!("{tag}-{i:02}.png")), &png_bytes).unwrap();
        }
        i += 1;
        if shows_scene(&shot) {
            return (true, secs, png_bytes);
        }
        if start.elapsed() >= limit {
            return (false, secs, png_bytes);
        }
    }
}

#[test]
fn a_headless_browser_renders_the_served_recording_and_not_an_empty_server() {
    let Some(chromium) = find_chromium() else {
        assert!(
            std::env::var_os("TAXPOSED_REQUIRE_BROWSER").is_none(),
            "TAXPOSED_REQUIRE_BROWSER is set but no chromium was found (apt install chromium)"
        );
        eprintln!("skipped: no chromium on PATH (apt install chromium, or set TAXPOSED_CHROMIUM)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let w = viz_support::weights_in(dir.path());
    let (web_port, grpc_port) = (free_port(), free_port());
    let saved = dir.path().join("served.rrd");
    let episode = root().join("recordings/2racks.mcap");
    let (mut server, url) = serve(
        &[
            episode.to_str().unwrap(),
            "--serve",
            "--web-port",
            &web_port.to_string(),
            "--grpc-port",
            &grpc_port.to_string(),
            "--save",
            saved.to_str().unwrap(),
        ],
        &w,
    );
    assert_eq!(
        url,
        format!("http://localhost:{web_port}/?url=rerun%2Bhttp://localhost:{grpc_port}/proxy")
    );
    // --save beside --serve: complete before the URL is printed.
    assert!(saved.is_file(), "--save file missing while serving");

    let mut browser = Browser::start(&chromium, 1600, 1000);
    let (shown, secs, png_bytes) = watch(&mut browser, &url, Duration::from_secs(180), "served");
    assert!(
        shown,
        "the browser did not show the scene within {secs:.0} s (TAXPOSED_SERVE_SHOTS=DIR keeps the screenshots)"
    );
    if let Some(dir) = std::env::var_os("TAXPOSED_SERVE_SHOTS") {
        std::fs::write(PathBuf::from(dir).join("served-final.png"), &png_bytes).unwrap();
    }

    // The control: the same web viewer, told to read a gRPC port where nothing serves. The
    // check must fail there (it would also pass on an empty viewer otherwise). It gets twice
    // the time the served recording needed, within 15–60 s.
    let empty_url = url.replace(&format!(":{grpc_port}/"), &format!(":{}/", free_port()));
    let control_limit = Duration::from_secs_f64((2.0 * secs).clamp(15.0, 60.0));
    let (control_shown, _, _) = watch(&mut browser, &empty_url, control_limit, "empty");
    assert!(
        !control_shown,
        "the check passed on a viewer that has no data"
    );
    drop(browser);

    let status = server
        .terminate(Duration::from_secs(10))
        .expect("viz --serve did not stop within 10 s of SIGTERM");
    assert!(
        status.success(),
        "viz --serve exited with {status} on SIGTERM"
    );
}

#[test]
fn a_taken_port_gets_one_line_and_exit_1_and_nothing_written() {
    let dir = tempfile::tempdir().unwrap();
    let w = viz_support::weights_in(dir.path());
    let episode = root().join("recordings/1rack.mcap");
    for flag in ["--web-port", "--grpc-port"] {
        let taken = TcpListener::bind(("127.0.0.1", 0)).unwrap();
        let port = taken.local_addr().unwrap().port();
        let other = free_port();
        let (web, grpc) = if flag == "--web-port" {
            (port, other)
        } else {
            (other, port)
        };
        let saved = dir.path().join("never.rrd");
        let report = dir.path().join("never.json");
        let o = Command::new(env!("CARGO_BIN_EXE_viz"))
            .arg(&episode)
            .args(["--serve", "--web-port", &web.to_string()])
            .args(["--grpc-port", &grpc.to_string()])
            .arg("--save")
            .arg(&saved)
            .arg("--report")
            .arg(&report)
            .arg("--weights")
            .arg(&w)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(
            err.starts_with(&format!(
                "viz: error: {flag} {port}: cannot listen on 127.0.0.1:{port}"
            )),
            "{err}"
        );
        assert!(o.stdout.is_empty(), "no URL may be printed");
        assert!(
            !saved.exists() && !report.exists(),
            "nothing may be written"
        );
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            usize::from(dir.path().join("random.bpk").exists()),
            "no temporary file may be left"
        );
        drop(taken);
    }
}
