//! A headless Chromium driven over the Chrome DevTools Protocol (CDP), for the browser test of
//! `viz --serve`: start it with software WebGL (SwiftShader, no GPU), open a URL, take
//! screenshots, and measure what they show. Everything has a deadline; the browser is killed
//! by its PID on drop.

use serde_json::{json, Value};
use std::io::{Read as _, Write as _};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The Chromium binary: `$TAXPOSED_CHROMIUM`, else the first of `chromium`, `chromium-browser`,
/// `google-chrome` on PATH.
pub fn find_chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("TAXPOSED_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    for dir in std::env::split_paths(&path) {
        for name in ["chromium", "chromium-browser", "google-chrome"] {
            let p = dir.join(name);
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

/// A running headless Chromium with one page, controlled over CDP.
pub struct Browser {
    child: Child,
    socket: tungstenite::WebSocket<TcpStream>,
    next_id: u64,
    _profile: tempfile::TempDir,
}

/// Wait for `f` to give `Some`, polling every 100 ms, up to `limit`.
fn poll<T>(limit: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let start = Instant::now();
    while start.elapsed() < limit {
        if let Some(v) = f() {
            return Some(v);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    None
}

/// `GET path` on 127.0.0.1:`port`, the body as a string (read to its `Content-Length`: the
/// DevTools server keeps the connection open, and does not answer HTTP/1.0).
fn http_get(port: u16, path: &str) -> std::io::Result<String> {
    let mut s = TcpStream::connect(("127.0.0.1", port))?;
    s.set_read_timeout(Some(Duration::from_secs(10)))?;
    write!(s, "GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n")?;
    let mut bytes = Vec::new();
    let mut chunk = [0u8; 8192];
    loop {
        let n = s.read(&mut chunk)?;
        if n == 0 {
            break;
        }
        bytes.extend_from_slice(&chunk[..n]);
        let text = String::from_utf8_lossy(&bytes);
        if let Some((head, body)) = text.split_once("\r\n\r\n") {
            let length = head.lines().find_map(|l| {
                let (k, v) = l.split_once(':')?;
                k.eq_ignore_ascii_case("content-length")
                    .then(|| v.trim().parse::<usize>().ok())?
            });
            if length.is_some_and(|len| body.len() >= len) {
                return Ok(body.to_owned());
            }
        }
    }
    Ok(String::new())
}

impl Browser {
    /// Start `chromium` headless at `width_px × height_px` with SwiftShader WebGL, and attach
    /// to its first page. Panics (a test helper) when it does not come up within 60 s.
    pub fn start(chromium: &Path, width_px: u32, height_px: u32) -> Self {
        let profile = tempfile::tempdir().expect("browser profile dir");
        let mut cmd = Command::new(chromium);
        cmd.args([
            "--headless=new",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--ignore-gpu-blocklist",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-extensions",
            "--hide-scrollbars",
            "--remote-debugging-port=0",
        ])
        .arg(format!("--window-size={width_px},{height_px}"))
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg("about:blank")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null());
        // Chromium refuses its sandbox as root (CI containers run as root).
        if is_root() {
            cmd.arg("--no-sandbox");
        }
        let mut child = cmd.spawn().expect("start chromium");
        let active = profile.path().join("DevToolsActivePort");
        let port: u16 = match poll(Duration::from_secs(60), || {
            std::fs::read_to_string(&active)
                .ok()
                .and_then(|t| t.lines().next().and_then(|l| l.trim().parse().ok()))
        }) {
            Some(p) => p,
            None => {
                child.kill().ok();
                panic!("chromium did not open its DevTools port within 60 s");
            }
        };
        let ws_url = poll(Duration::from_secs(30), || {
            let list: Value = serde_json::from_str(&http_get(port, "/json/list").ok()?).ok()?;
            list.as_array()?
                .iter()
                .find(|t| t["type"] == "page")
                .and_then(|t| t["webSocketDebuggerUrl"].as_str().map(str::to_owned))
        });
        let Some(ws_url) = ws_url else {
            child.kill().ok();
            panic!("chromium listed no page target on port {port}");
        };
        let stream = TcpStream::connect(("127.0.0.1", port)).expect("connect to DevTools");
        stream
            .set_read_timeout(Some(Duration::from_secs(60)))
            .expect("socket timeout");
        let (socket, _) = tungstenite::client(ws_url.as_str(), stream).expect("CDP handshake");
        Self {
            child,
            socket,
            next_id: 1,
            _profile: profile,
        }
    }

    /// Send one CDP command and return its `result` (events in between are skipped).
    pub fn call(&mut self, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        let msg = json!({ "id": id, "method": method, "params": params }).to_string();
        self.socket
            .send(tungstenite::Message::Text(msg.into()))
            .expect("CDP send");
        loop {
            let reply = self.socket.read().expect("CDP reply");
            let tungstenite::Message::Text(text) = reply else {
                continue;
            };
            let v: Value = serde_json::from_str(text.as_str()).expect("CDP JSON");
            if v["id"] == id {
                if let Some(err) = v.get("error") {
                    panic!("CDP {method} failed: {err}");
                }
                return v["result"].clone();
            }
        }
    }

    /// Open `url` in the page.
    pub fn navigate(&mut self, url: &str) {
        self.call("Page.navigate", json!({ "url": url }));
    }

    /// A PNG screenshot of the page, decoded.
    pub fn screenshot(&mut self) -> (Vec<u8>, Shot) {
        let r = self.call("Page.captureScreenshot", json!({ "format": "png" }));
        use base64::Engine as _;
        let png_bytes = base64::engine::general_purpose::STANDARD
            .decode(r["data"].as_str().expect("screenshot data"))
            .expect("screenshot base64");
        let shot = Shot::decode(&png_bytes);
        (png_bytes, shot)
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        self.child.kill().ok();
        self.child.wait().ok();
    }
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

/// A decoded screenshot: RGB8, row-major.
pub struct Shot {
    /// `[height, width, 3]` bytes.
    pub rgb: Vec<u8>,
}

impl Shot {
    /// Decode a PNG (RGB or RGBA, 8 bit).
    pub fn decode(png_bytes: &[u8]) -> Self {
        let mut decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
        decoder.set_transformations(png::Transformations::normalize_to_color8());
        let mut reader = decoder.read_info().expect("PNG header");
        let mut buf = vec![0; reader.output_buffer_size().expect("PNG size")];
        let info = reader.next_frame(&mut buf).expect("PNG frame");
        let channels = info.color_type.samples();
        let rgb = buf[..info.buffer_size()]
            .chunks_exact(channels)
            .flat_map(|p| {
                if channels >= 3 {
                    [p[0], p[1], p[2]]
                } else {
                    [p[0], p[0], p[0]]
                }
            })
            .collect();
        Self { rgb }
    }

    /// The share of pixels that are strongly coloured: HSV saturation ≥ 0.5 and value ≥ 0.35.
    /// Rerun's chrome (panels, text, the welcome and loading screens) is grey; the scene's
    /// clouds, heatmap and placements are colour.
    pub fn colourful_share(&self) -> f64 {
        let n = self.rgb.len() / 3;
        let coloured = self
            .rgb
            .chunks_exact(3)
            .filter(|p| {
                let max = *p.iter().max().unwrap_or(&0) as f64;
                let min = *p.iter().min().unwrap_or(&0) as f64;
                max >= 0.35 * 255.0 && (max - min) >= 0.5 * max
            })
            .count();
        coloured as f64 / n.max(1) as f64
    }

    /// The number of distinct colours after quantising each channel to 3 bits (512 bins that
    /// hold at least 0.01 % of the pixels): a blank page has a handful, a 3-D scene hundreds.
    pub fn distinct_colours(&self) -> usize {
        let mut bins = vec![0usize; 512];
        for p in self.rgb.chunks_exact(3) {
            let b =
                ((p[0] >> 5) as usize) << 6 | ((p[1] >> 5) as usize) << 3 | (p[2] >> 5) as usize;
            bins[b] += 1;
        }
        let n = self.rgb.len() / 3;
        let min_count = (n / 10_000).max(1);
        bins.iter().filter(|&&c| c >= min_count).count()
    }
}
