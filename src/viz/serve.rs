//! `viz --serve`: host the recording on a gRPC server and the Rerun web viewer (wasm + html,
//! built into rerun's `re_web_viewer_server` crate) on an HTTP server, so that a browser on
//! another machine (through `ssh -L`) can open it. Needs the `web` cargo feature.
//!
//! Both servers bind to [`DEFAULT_BIND_IP`] (loopback) unless told otherwise: a recording of a
//! user's scene is not published to the network by default.

use std::net::{IpAddr, Ipv4Addr, SocketAddr, TcpListener};

/// The default address both servers bind to: loopback only.
pub const DEFAULT_BIND_IP: IpAddr = IpAddr::V4(Ipv4Addr::LOCALHOST);
/// The default port of the web viewer's HTTP server (Rerun's own default).
pub const DEFAULT_WEB_PORT: u16 = 9090;
/// The default port of the gRPC server the web viewer reads the recording from (Rerun's own
/// default).
pub const DEFAULT_GRPC_PORT: u16 = 9876;
/// The share of this machine's memory the gRPC server may buffer for viewers that connect late
/// (Rerun's `serve_grpc` default). Past it the oldest temporal data is dropped; static data never.
pub const GRPC_MEMORY_FRACTION: f32 = 0.25;

/// Where `viz --serve` listens.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServeConfig {
    /// The address both servers bind to (`--bind`).
    pub bind_ip: IpAddr,
    /// The web viewer's HTTP port (`--web-port`), 1–65535.
    pub web_port: u16,
    /// The gRPC port (`--grpc-port`), 1–65535, not `web_port`.
    pub grpc_port: u16,
}

impl Default for ServeConfig {
    fn default() -> Self {
        Self {
            bind_ip: DEFAULT_BIND_IP,
            web_port: DEFAULT_WEB_PORT,
            grpc_port: DEFAULT_GRPC_PORT,
        }
    }
}

/// Errors of `--serve` before or while the servers start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// A port is taken by another program (or not ours to bind).
    #[error("{flag} {port}: cannot listen on {addr}: {source}")]
    PortUnavailable {
        /// The flag that set the port (`--web-port` or `--grpc-port`).
        flag: &'static str,
        /// The port.
        port: u16,
        /// The address tried.
        addr: SocketAddr,
        /// Why (typically "Address already in use").
        source: std::io::Error,
    },
    /// The web viewer's HTTP server did not start.
    #[error("--web-port {port}: the web viewer did not start: {why}")]
    WebViewer {
        /// The port.
        port: u16,
        /// What the server reported.
        why: String,
    },
    /// The gRPC server sink could not be made.
    #[error("--grpc-port {port}: the gRPC server did not start: {why}")]
    Grpc {
        /// The port.
        port: u16,
        /// What the SDK reported.
        why: String,
    },
    /// This binary was built without the `web` feature.
    #[error("--serve needs the `web` feature, which this build of viz lacks (cargo build --release --features web)")]
    NoWebFeature,
}

impl ServeConfig {
    /// The host the printed URLs name: the bind address, or `localhost` for loopback and for
    /// an unspecified address (`0.0.0.0`, where the user substitutes the machine's name).
    pub fn url_host(&self) -> String {
        if self.bind_ip.is_loopback() || self.bind_ip.is_unspecified() {
            "localhost".to_owned()
        } else {
            match self.bind_ip {
                IpAddr::V4(ip) => ip.to_string(),
                IpAddr::V6(ip) => format!("[{ip}]"),
            }
        }
    }

    /// The gRPC URL of the recording, e.g. `rerun+http://localhost:9876/proxy` (what a native
    /// `rerun` viewer connects to).
    pub fn grpc_url(&self) -> String {
        format!("rerun+http://{}:{}/proxy", self.url_host(), self.grpc_port)
    }

    /// The one URL to open in a browser: the web viewer, told where the recording is, e.g.
    /// `http://localhost:9090/?url=rerun%2Bhttp://localhost:9876/proxy`.
    pub fn viewer_url(&self) -> String {
        format!(
            "http://{}:{}/?url={}",
            self.url_host(),
            self.web_port,
            self.grpc_url().replace('+', "%2B")
        )
    }

    /// Check that both ports can be bound now, before any work is done, so a taken port costs
    /// one line and nothing else. (The gRPC server binds on a background thread and only logs
    /// a failure, so this is where a taken gRPC port is caught.)
    pub fn check_ports_free(&self) -> Result<(), ServeError> {
        for (flag, port) in [
            ("--web-port", self.web_port),
            ("--grpc-port", self.grpc_port),
        ] {
            let addr = SocketAddr::new(self.bind_ip, port);
            TcpListener::bind(addr).map_err(|source| ServeError::PortUnavailable {
                flag,
                port,
                addr,
                source,
            })?;
        }
        Ok(())
    }
}

/// The running servers of a finished `--serve` recording. They serve until this is dropped;
/// [`Serving::wait_for_interrupt`] blocks until Ctrl-C (SIGINT) or SIGTERM.
pub struct Serving {
    // Field order is drop order: the stream (and with it the gRPC server) first, then the HTTP
    // server.
    stream: rerun::RecordingStream,
    #[cfg(feature = "web")]
    _web: re_web_viewer_server::WebViewerServer,
    config: ServeConfig,
}

impl Serving {
    /// The URL to open in a browser.
    pub fn viewer_url(&self) -> String {
        self.config.viewer_url()
    }

    /// Where the servers listen.
    pub fn config(&self) -> &ServeConfig {
        &self.config
    }

    /// Block until SIGINT or SIGTERM arrives, then return (the caller drops `self`, which stops
    /// both servers). Errors only when the signal handlers cannot be installed.
    pub fn wait_for_interrupt(&self) -> std::io::Result<()> {
        use std::sync::atomic::{AtomicBool, Ordering};
        use std::sync::Arc;
        let stop = Arc::new(AtomicBool::new(false));
        for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            signal_hook::flag::register(signal, Arc::clone(&stop))?;
        }
        while !stop.load(Ordering::Relaxed) {
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        Ok(())
    }
}

impl Drop for Serving {
    fn drop(&mut self) {
        self.stream.disconnect();
    }
}

/// Start the web viewer's HTTP server on `config` (the gRPC server is a sink of the stream, see
/// [`grpc_sink`]).
#[cfg(feature = "web")]
pub(crate) fn start_web_viewer(
    config: &ServeConfig,
) -> Result<re_web_viewer_server::WebViewerServer, ServeError> {
    re_web_viewer_server::WebViewerServer::new(&config.bind_ip.to_string(), config.web_port.into())
        .map_err(|e| ServeError::WebViewer {
            port: config.web_port,
            why: e.to_string(),
        })
}

/// The gRPC server sink on `config`, buffering up to [`GRPC_MEMORY_FRACTION`] of memory for
/// viewers that connect after the recording is complete.
#[cfg(feature = "web")]
pub(crate) fn grpc_sink(
    config: &ServeConfig,
) -> Result<rerun::grpc_server::GrpcServerSink, ServeError> {
    let options = rerun::ServerOptions {
        memory_limit: rerun::MemoryLimit::from_fraction_of_total(GRPC_MEMORY_FRACTION),
        ..Default::default()
    };
    rerun::grpc_server::GrpcServerSink::new(&config.bind_ip.to_string(), config.grpc_port, options)
        .map_err(|e| ServeError::Grpc {
            port: config.grpc_port,
            why: e.to_string(),
        })
}

#[cfg(feature = "web")]
impl Serving {
    pub(crate) fn new(
        stream: rerun::RecordingStream,
        web: re_web_viewer_server::WebViewerServer,
        config: ServeConfig,
    ) -> Self {
        Self {
            stream,
            _web: web,
            config,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_name_localhost_for_loopback_and_percent_encode_the_scheme() {
        let c = ServeConfig::default();
        assert_eq!(c.grpc_url(), "rerun+http://localhost:9876/proxy");
        assert_eq!(
            c.viewer_url(),
            "http://localhost:9090/?url=rerun%2Bhttp://localhost:9876/proxy"
        );
        let c = ServeConfig {
            bind_ip: "10.1.2.3".parse().unwrap(),
            web_port: 8000,
            grpc_port: 8001,
        };
        assert_eq!(
            c.viewer_url(),
            "http://10.1.2.3:8000/?url=rerun%2Bhttp://10.1.2.3:8001/proxy"
        );
        let c = ServeConfig {
            bind_ip: "::1".parse().unwrap(),
            ..c
        };
        assert_eq!(c.url_host(), "localhost");
    }

    #[test]
    fn a_taken_port_is_named_with_its_flag() {
        let taken = TcpListener::bind((DEFAULT_BIND_IP, 0)).unwrap();
        let port = taken.local_addr().unwrap().port();
        let free = TcpListener::bind((DEFAULT_BIND_IP, 0)).unwrap();
        let free_port = free.local_addr().unwrap().port();
        drop(free);
        let c = ServeConfig {
            bind_ip: DEFAULT_BIND_IP,
            web_port: free_port,
            grpc_port: port,
        };
        let e = c.check_ports_free().unwrap_err().to_string();
        assert!(e.starts_with(&format!("--grpc-port {port}: ")), "{e}");
        let c = ServeConfig {
            web_port: port,
            grpc_port: free_port,
            ..c
        };
        let e = c.check_ports_free().unwrap_err().to_string();
        assert!(e.starts_with(&format!("--web-port {port}: ")), "{e}");
        drop(taken);
        assert!(c.check_ports_free().is_ok());
    }
}
