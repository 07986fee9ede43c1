//! `watch --metrics [HOST:]PORT`: the run's live figures for monitoring.
//! `/metrics` serves them as OpenMetrics text (the `prometheus-client`
//! crate's registry and encoder): a histogram of per-slice latency (ms
//! buckets), slices in, rings out, discarded sections, the lag in slices
//! and the smoothing, tracking and sink stages' busy time. `/` serves one self-contained page (no
//! script or style from outside the machine) that polls `/status.json`
//! twice a second and draws latency over the slices and the area profile
//! of the rings so far. The HTTP server (`tiny_http`) runs on threads of
//! its own: the pipeline only bumps atomics and appends to a short-held
//! list, so a client that stalls never slows it.
//!
//! It listens on the loopback address unless the user names another host;
//! it has no authentication (a warning says so when it listens on every
//! interface).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::Histogram;
use prometheus_client::registry::Registry;

use crate::core::error::{Error, Result};

/// Upper bounds of the latency histogram's buckets, ms.
pub const LATENCY_BUCKETS_MS: [f64; 12] = [
    0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 5000.0,
];

/// The page the server's `/` answers with.
const PAGE: &str = include_str!("live_page.html");

/// What the page plots, kept as the rings arrive.
#[derive(Default)]
struct View {
    /// (slice, latency ms) per slice that finalised a ring.
    latency: Vec<(usize, f64)>,
    /// (arc length mm, area mm²) per ring.
    profile: Vec<(f64, f64)>,
}

/// The live figures of one run.
pub struct LiveMetrics {
    registry: Registry,
    latency: Histogram,
    slices_in: Counter,
    rings_out: Counter,
    discarded: Counter,
    lag: Gauge,
    sink_busy_ms: Counter<f64, AtomicU64>,
    smoothing_busy_ms: Counter<f64, AtomicU64>,
    tracking_busy_ms: Counter<f64, AtomicU64>,
    view: Mutex<View>,
}

/// The stages whose busy time the metrics count.
#[derive(Debug, Clone, Copy)]
pub enum Stage {
    Smoothing,
    Tracking,
    Sink,
}

impl LiveMetrics {
    pub fn new() -> Arc<Self> {
        let mut registry = Registry::default();
        let latency = Histogram::new(LATENCY_BUCKETS_MS);
        let (slices_in, rings_out, discarded) =
            (Counter::default(), Counter::default(), Counter::default());
        let lag = Gauge::default();
        let sink_busy_ms = Counter::<f64, AtomicU64>::default();
        let smoothing_busy_ms = Counter::<f64, AtomicU64>::default();
        let tracking_busy_ms = Counter::<f64, AtomicU64>::default();
        registry.register(
            "lumenmesh_slice_latency_ms",
            "Per slice: from its arrival (visible in the folder) to the emission of the last ring it finalises, ms",
            latency.clone(),
        );
        registry.register("lumenmesh_slices_in", "Slices arrived", slices_in.clone());
        registry.register("lumenmesh_rings_out", "Rings emitted", rings_out.clone());
        registry.register(
            "lumenmesh_discarded_sections",
            "Sections discarded (no contour, or crossing their neighbour)",
            discarded.clone(),
        );
        registry.register(
            "lumenmesh_lag_slices",
            "Slices arrived beyond the last that finalised a ring",
            lag.clone(),
        );
        registry.register(
            "lumenmesh_sink_busy_ms",
            "Time the sink stage spent writing and summarising rings, ms",
            sink_busy_ms.clone(),
        );
        registry.register(
            "lumenmesh_smoothing_busy_ms",
            "Time the field stage spent smoothing slices, ms",
            smoothing_busy_ms.clone(),
        );
        registry.register(
            "lumenmesh_tracking_busy_ms",
            "Time the mesher stage spent tracking and making rings, ms",
            tracking_busy_ms.clone(),
        );
        Arc::new(LiveMetrics {
            registry,
            latency,
            slices_in,
            rings_out,
            discarded,
            lag,
            sink_busy_ms,
            smoothing_busy_ms,
            tracking_busy_ms,
            view: Mutex::new(View::default()),
        })
    }

    pub fn slice_arrived(&self) {
        self.slices_in.inc();
    }

    pub fn ring_out(&self, arc_length_mm: f64, area_mm2: f64) {
        self.rings_out.inc();
        if let Ok(mut v) = self.view.lock() {
            v.profile.push((arc_length_mm, area_mm2));
        }
    }

    /// Slice `k`'s latency, once its last ring is out, ms.
    pub fn slice_latency(&self, k: usize, ms: f64) {
        self.latency.observe(ms);
        if let Ok(mut v) = self.view.lock() {
            v.latency.push((k, ms));
        }
    }

    pub fn discarded(&self) {
        self.discarded.inc();
    }

    pub fn lag(&self, slices: usize) {
        self.lag.set(slices as i64);
    }

    /// Adds `ms` of work to `stage`'s busy time.
    pub fn busy(&self, stage: Stage, ms: f64) {
        match stage {
            Stage::Smoothing => self.smoothing_busy_ms.inc_by(ms),
            Stage::Tracking => self.tracking_busy_ms.inc_by(ms),
            Stage::Sink => self.sink_busy_ms.inc_by(ms),
        };
    }

    /// The OpenMetrics text of every figure.
    pub fn text(&self) -> String {
        let mut out = String::new();
        // encoding into a String cannot fail
        let _ = encode(&mut out, &self.registry);
        out
    }

    /// What the page plots, as JSON.
    pub fn status_json(&self) -> String {
        let v = self
            .view
            .lock()
            .map(|v| (v.latency.clone(), v.profile.clone()));
        let (latency, profile) = v.unwrap_or_default();
        serde_json::json!({
            "slices_in": self.slices_in.get(),
            "rings_out": self.rings_out.get(),
            "lag_slices": self.lag.get(),
            "latency_ms": latency,
            "profile_mm_mm2": profile,
        })
        .to_string()
    }
}

/// `[HOST:]PORT` → `HOST:PORT`, the host 127.0.0.1 unless given.
pub fn listen_address(spec: &str) -> String {
    if spec.contains(':') {
        spec.to_string()
    } else {
        format!("127.0.0.1:{spec}")
    }
}

/// Warns once (on stderr) when `address` listens on every interface:
/// `what` has no authentication.
pub fn warn_if_open(flag: &str, address: &str, what: &str) {
    if address.starts_with("0.0.0.0") || address.starts_with("[::]") {
        eprintln!("lumenmesh: warning: {flag} {address} listens on every interface; {what}");
    }
}

/// The running server: stops and joins when dropped.
pub struct Server {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    /// The address it listens on.
    pub address: String,
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Serves `metrics` on `[HOST:]PORT` (two worker threads).
///
/// # Errors
/// The address does not parse or cannot be bound (named in the error).
pub fn serve(spec: &str, metrics: Arc<LiveMetrics>) -> Result<Server> {
    let address = listen_address(spec);
    let server = tiny_http::Server::http(&address)
        .map_err(|e| Error::Config(format!("--metrics {spec}: cannot listen on {address}: {e}")))?;
    warn_if_open(
        "--metrics",
        &address,
        "the metrics and the live page have no authentication",
    );
    let address = server
        .server_addr()
        .to_ip()
        .map_or(address, |a| a.to_string());
    let server = Arc::new(server);
    let stop = Arc::new(AtomicBool::new(false));
    let threads = (0..2)
        .map(|i| {
            let (server, metrics, stop) = (server.clone(), metrics.clone(), stop.clone());
            std::thread::Builder::new()
                .name(format!("metrics-{i}"))
                .spawn(move || answer(&server, &metrics, &stop))
                .map_err(|e| Error::Study(format!("cannot start the metrics server: {e}")))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Server {
        stop,
        threads,
        address,
    })
}

/// A worker: answers requests until `stop`.
fn answer(server: &tiny_http::Server, metrics: &LiveMetrics, stop: &AtomicBool) {
    while !stop.load(Ordering::Relaxed) {
        let Ok(Some(req)) = server.recv_timeout(Duration::from_millis(100)) else {
            continue;
        };
        let (body, kind) = match req.url() {
            "/metrics" => (
                metrics.text(),
                "application/openmetrics-text; version=1.0.0; charset=utf-8",
            ),
            "/status.json" => (metrics.status_json(), "application/json"),
            "/" | "/index.html" => (PAGE.to_string(), "text/html; charset=utf-8"),
            _ => {
                let _ = req
                    .respond(tiny_http::Response::from_string("not found").with_status_code(404));
                continue;
            }
        };
        let header = tiny_http::Header::from_bytes(&b"Content-Type"[..], kind.as_bytes());
        let mut resp = tiny_http::Response::from_string(body);
        if let Ok(h) = header {
            resp = resp.with_header(h);
        }
        // a client gone or stalled: its answer is dropped, the run goes on
        let _ = req.respond(resp);
    }
}
