//! `watch --igtl [HOST:]PORT`: the growing mesh for 3D Slicer (its
//! OpenIGTLinkIF module connects as a client) and any OpenIGTLink client.
//! Protocol version 1 headers (58 bytes, big-endian: version, type,
//! device name, time stamp, body size, CRC-64 ECMA-182 of the body), each
//! message written whole:
//! - `POLYDATA` `lumenmesh_surface`: the quad surface so far (points in
//!   the output frame, mm; quads as POLYGONS; per-point `area_mm2`, the
//!   ring's cross-section area, as a scalar attribute);
//! - `POLYDATA` `lumenmesh_centerline`: the ring centres as one LINE;
//! - `STRING` `lumenmesh_status`: slices in, rings out, lag, latency p50 /
//!   p99 and the narrowest ring so far.
//!
//! The sink appends each ring to a shared surface (cheap); a broadcaster
//! thread encodes a fresh snapshot at most `viewer.max_hz` times a second
//! (and once at the end) and hands it to each client's writer thread
//! through a one-message slot: the latest snapshot wins, one not yet taken
//! is replaced and counted as dropped. A client that connects late gets
//! the current snapshot; one that stalls or leaves only loses its own
//! snapshots. OpenIGTLink has no authentication: the server listens on the
//! loopback address unless the user names another host.

use std::io::Write;
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime};

use crate::core::error::{Error, Result};

/// CRC-64 ECMA-182 (polynomial 0x42F0E1EBA9EA3693, not reflected, initial
/// value 0, no final xor), as OpenIGTLink checks its bodies.
pub fn crc64_ecma182(data: &[u8]) -> u64 {
    const POLY: u64 = 0x42F0_E1EB_A9EA_3693;
    let mut crc = 0u64;
    for &b in data {
        crc ^= (b as u64) << 56;
        for _ in 0..8 {
            crc = if crc & (1 << 63) != 0 {
                (crc << 1) ^ POLY
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// A whole OpenIGTLink (version 1 header) message of `kind` for `device`.
pub fn message(kind: &str, device: &str, body: &[u8]) -> Vec<u8> {
    let mut m = Vec::with_capacity(58 + body.len());
    m.extend_from_slice(&1u16.to_be_bytes());
    let field = |s: &str, n: usize, m: &mut Vec<u8>| {
        let mut b = s.as_bytes()[..s.len().min(n)].to_vec();
        b.resize(n, 0);
        m.extend_from_slice(&b);
    };
    field(kind, 12, &mut m);
    field(device, 20, &mut m);
    // time stamp: seconds since 1970 in the high 32 bits, the fraction in
    // the low 32
    let t = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .unwrap_or_default();
    let frac = ((t.subsec_nanos() as u64) << 32) / 1_000_000_000;
    m.extend_from_slice(&((t.as_secs() << 32) | frac).to_be_bytes());
    m.extend_from_slice(&(body.len() as u64).to_be_bytes());
    m.extend_from_slice(&crc64_ecma182(body).to_be_bytes());
    m.extend_from_slice(body);
    m
}

/// A POLYDATA body: `points` (mm), cells of `lines` and `polygons` (each a
/// list of point indices), and per-point scalar attributes `(name,
/// values)`.
pub fn polydata_body(
    points: &[[f32; 3]],
    lines: &[Vec<u32>],
    polygons: &[Vec<u32>],
    point_scalars: &[(&str, &[f32])],
) -> Vec<u8> {
    let cells_size = |cells: &[Vec<u32>]| cells.iter().map(|c| 4 * (1 + c.len())).sum::<usize>();
    let mut b = Vec::new();
    let u32s = |v: usize, b: &mut Vec<u8>| b.extend_from_slice(&(v as u32).to_be_bytes());
    u32s(points.len(), &mut b);
    u32s(0, &mut b); // vertices
    u32s(0, &mut b);
    u32s(lines.len(), &mut b);
    u32s(cells_size(lines), &mut b);
    u32s(polygons.len(), &mut b);
    u32s(cells_size(polygons), &mut b);
    u32s(0, &mut b); // triangle strips
    u32s(0, &mut b);
    u32s(point_scalars.len(), &mut b);
    for p in points {
        for v in p {
            b.extend_from_slice(&v.to_be_bytes());
        }
    }
    for cells in [lines, polygons] {
        for c in cells {
            u32s(c.len(), &mut b);
            for &i in c {
                b.extend_from_slice(&i.to_be_bytes());
            }
        }
    }
    for (_, values) in point_scalars {
        b.push(0x00); // POINT_DATA scalars
        b.push(1); // one component
        u32s(values.len(), &mut b);
    }
    let mut names = Vec::new();
    for (name, _) in point_scalars {
        names.extend_from_slice(name.as_bytes());
        names.push(0);
    }
    if names.len() % 2 == 1 {
        names.push(0);
    }
    b.extend_from_slice(&names);
    for (_, values) in point_scalars {
        for v in *values {
            b.extend_from_slice(&v.to_be_bytes());
        }
    }
    b
}

/// A STRING body: US-ASCII / UTF-8 text (encoding 106 = UTF-8).
pub fn string_body(text: &str) -> Vec<u8> {
    let bytes = &text.as_bytes()[..text.len().min(u16::MAX as usize)];
    let mut b = Vec::with_capacity(4 + bytes.len());
    b.extend_from_slice(&106u16.to_be_bytes());
    b.extend_from_slice(&(bytes.len() as u16).to_be_bytes());
    b.extend_from_slice(bytes);
    b
}

/// The surface so far, as the sink appends it.
#[derive(Default)]
struct Surface {
    nodes_per_ring: usize,
    points: Vec<[f32; 3]>,
    area: Vec<f32>,
    centres: Vec<[f32; 3]>,
    status: String,
    /// Bumped on every change: the broadcaster encodes only what changed.
    version: u64,
}

/// One client's slot: the latest snapshot not yet written.
struct Client {
    slot: Mutex<Option<Arc<Vec<u8>>>>,
    ready: Condvar,
    gone: AtomicBool,
    /// A snapshot is being written.
    writing: AtomicBool,
}

/// Counters for the report.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct ViewerStats {
    pub clients: u64,
    pub snapshots: u64,
    /// Snapshots replaced before a client took them (stalled or slow).
    pub dropped: u64,
}

/// The running OpenIGTLink server.
pub struct IgtlServer {
    surface: Arc<Mutex<Surface>>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    counters: Arc<[AtomicU64; 3]>,
    clients: Arc<Mutex<Vec<Arc<Client>>>>,
    /// The address it listens on.
    pub address: String,
}

impl IgtlServer {
    /// Listens on `[HOST:]PORT` (127.0.0.1 unless a host is given) and
    /// sends snapshots at most `max_hz` times a second.
    ///
    /// # Errors
    /// The address cannot be bound (named in the error).
    pub fn start(spec: &str, nodes_per_ring: usize, max_hz: f64) -> Result<Self> {
        let address = crate::stream::metrics::listen_address(spec);
        let listener = TcpListener::bind(&address).map_err(|e| {
            Error::Config(format!("--igtl {spec}: cannot listen on {address}: {e}"))
        })?;
        if address.starts_with("0.0.0.0") || address.starts_with("[::]") {
            eprintln!(
                "lumenmesh: warning: --igtl {address} listens on every interface; OpenIGTLink has no authentication"
            );
        }
        let address = listener.local_addr().map_or(address, |a| a.to_string());
        listener
            .set_nonblocking(true)
            .map_err(|e| Error::Config(format!("--igtl {address}: {e}")))?;
        let surface = Arc::new(Mutex::new(Surface {
            nodes_per_ring,
            ..Surface::default()
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let counters: Arc<[AtomicU64; 3]> = Arc::new(Default::default());
        let clients: Arc<Mutex<Vec<Arc<Client>>>> = Arc::new(Mutex::new(Vec::new()));
        let latest: Arc<Mutex<Option<Arc<Vec<u8>>>>> = Arc::new(Mutex::new(None));
        let mut threads = Vec::new();
        {
            let (stop, clients, latest, counters) = (
                stop.clone(),
                clients.clone(),
                latest.clone(),
                counters.clone(),
            );
            threads.push(std::thread::spawn(move || {
                accept_loop(&listener, &stop, &clients, &latest, &counters)
            }));
        }
        {
            let (surface, stop, clients, latest, counters) = (
                surface.clone(),
                stop.clone(),
                clients.clone(),
                latest.clone(),
                counters.clone(),
            );
            let period = Duration::from_secs_f64(1.0 / max_hz.max(0.01));
            threads.push(std::thread::spawn(move || {
                broadcast_loop(&surface, &stop, &clients, &latest, &counters, period)
            }));
        }
        Ok(IgtlServer {
            surface,
            stop,
            threads,
            counters,
            clients,
            address,
        })
    }

    /// A ring is out: its nodes and centre (output frame, mm) and area.
    pub fn add_ring(&self, nodes: &[[f64; 3]], centre: [f64; 3], area_mm2: f64) {
        if let Ok(mut s) = self.surface.lock() {
            let f = |p: &[f64; 3]| [p[0] as f32, p[1] as f32, p[2] as f32];
            s.points.extend(nodes.iter().map(f));
            s.area
                .extend(std::iter::repeat_n(area_mm2 as f32, nodes.len()));
            s.centres.push(f(&centre));
            s.version += 1;
        }
    }

    /// The status text the next snapshot carries.
    pub fn set_status(&self, text: String) {
        if let Ok(mut s) = self.surface.lock()
            && s.status != text
        {
            s.status = text;
            s.version += 1;
        }
    }

    /// Sends the last snapshot, gives the clients up to `linger` to take
    /// it, stops and returns the counters.
    pub fn finish(mut self, linger: Duration) -> ViewerStats {
        // the broadcaster's final round
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        let t0 = Instant::now();
        loop {
            let pending = self.clients.lock().is_ok_and(|cs| {
                cs.iter().any(|c| {
                    !c.gone.load(Ordering::Relaxed)
                        && (c.writing.load(Ordering::Relaxed)
                            || c.slot.lock().is_ok_and(|s| s.is_some()))
                })
            });
            if !pending || t0.elapsed() > linger {
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        if let Ok(cs) = self.clients.lock() {
            for c in cs.iter() {
                c.gone.store(true, Ordering::Relaxed);
                c.ready.notify_all();
            }
        }
        ViewerStats {
            clients: self.counters[0].load(Ordering::Relaxed),
            snapshots: self.counters[1].load(Ordering::Relaxed),
            dropped: self.counters[2].load(Ordering::Relaxed),
        }
    }
}

/// The snapshot of `s`: the surface, the centre line and the status, one
/// buffer of three messages.
fn snapshot(s: &Surface) -> Vec<u8> {
    let n = s.nodes_per_ring.max(1);
    let rings = s.points.len() / n;
    let quads: Vec<Vec<u32>> = (0..rings.saturating_sub(1))
        .flat_map(|r| {
            (0..n).map(move |i| {
                let (a, b) = ((r * n + i) as u32, (r * n + (i + 1) % n) as u32);
                vec![a, b, b + n as u32, a + n as u32]
            })
        })
        .collect();
    let line: Vec<Vec<u32>> = if s.centres.len() >= 2 {
        vec![(0..s.centres.len() as u32).collect()]
    } else {
        Vec::new()
    };
    let mut out = message(
        "POLYDATA",
        "lumenmesh_surface",
        &polydata_body(&s.points, &[], &quads, &[("area_mm2", &s.area)]),
    );
    out.extend(message(
        "POLYDATA",
        "lumenmesh_centerline",
        &polydata_body(&s.centres, &line, &[], &[]),
    ));
    out.extend(message(
        "STRING",
        "lumenmesh_status",
        &string_body(&s.status),
    ));
    out
}

/// Hands `snap` to every client (replacing what it had not taken).
fn publish(clients: &Mutex<Vec<Arc<Client>>>, snap: &Arc<Vec<u8>>, counters: &[AtomicU64; 3]) {
    counters[1].fetch_add(1, Ordering::Relaxed);
    if let Ok(mut cs) = clients.lock() {
        cs.retain(|c| !c.gone.load(Ordering::Relaxed));
        for c in cs.iter() {
            if let Ok(mut slot) = c.slot.lock() {
                if slot.replace(snap.clone()).is_some() {
                    counters[2].fetch_add(1, Ordering::Relaxed);
                }
                c.ready.notify_one();
            }
        }
    }
}

fn broadcast_loop(
    surface: &Mutex<Surface>,
    stop: &AtomicBool,
    clients: &Mutex<Vec<Arc<Client>>>,
    latest: &Mutex<Option<Arc<Vec<u8>>>>,
    counters: &[AtomicU64; 3],
    period: Duration,
) {
    let mut sent = u64::MAX;
    loop {
        let last_round = stop.load(Ordering::Relaxed);
        let snap = surface
            .lock()
            .ok()
            .filter(|s| s.version != sent && !s.points.is_empty())
            .map(|s| {
                sent = s.version;
                Arc::new(snapshot(&s))
            });
        if let Some(snap) = snap {
            if let Ok(mut l) = latest.lock() {
                *l = Some(snap.clone());
            }
            publish(clients, &snap, counters);
        }
        if last_round {
            return;
        }
        std::thread::sleep(period);
    }
}

fn accept_loop(
    listener: &TcpListener,
    stop: &AtomicBool,
    clients: &Mutex<Vec<Arc<Client>>>,
    latest: &Mutex<Option<Arc<Vec<u8>>>>,
    counters: &[AtomicU64; 3],
) {
    while !stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, _)) => {
                counters[0].fetch_add(1, Ordering::Relaxed);
                let client = Arc::new(Client {
                    // a late client gets the current snapshot at once
                    slot: Mutex::new(latest.lock().ok().and_then(|l| l.clone())),
                    ready: Condvar::new(),
                    gone: AtomicBool::new(false),
                    writing: AtomicBool::new(false),
                });
                if let Ok(mut cs) = clients.lock() {
                    cs.push(client.clone());
                }
                std::thread::spawn(move || write_loop(stream, &client));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    }
}

/// A client's writer: takes the latest snapshot and writes it whole.
fn write_loop(mut stream: TcpStream, c: &Client) {
    let _ = stream.set_nodelay(true);
    let _ = stream.set_nonblocking(false);
    loop {
        let snap = {
            let Ok(mut slot) = c.slot.lock() else { return };
            while slot.is_none() && !c.gone.load(Ordering::Relaxed) {
                slot = match c.ready.wait_timeout(slot, Duration::from_millis(200)) {
                    Ok((s, _)) => s,
                    Err(_) => return,
                };
            }
            match slot.take() {
                Some(s) => {
                    c.writing.store(true, Ordering::Relaxed);
                    s
                }
                None => return,
            }
        };
        let ok = stream.write_all(&snap).and_then(|_| stream.flush()).is_ok();
        c.writing.store(false, Ordering::Relaxed);
        if !ok {
            c.gone.store(true, Ordering::Relaxed);
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// CRC-64 ECMA-182's check value: "123456789" → 0x6C40DF5F0B497347.
    #[test]
    fn crc64_matches_the_ecma_182_check_value() {
        assert_eq!(crc64_ecma182(b"123456789"), 0x6C40_DF5F_0B49_7347);
        assert_eq!(crc64_ecma182(b""), 0);
    }

    #[test]
    fn a_message_has_the_58_byte_header_and_its_body() {
        let body = string_body("slices in 3");
        let m = message("STRING", "lumenmesh_status", &body);
        assert_eq!(m.len(), 58 + body.len());
        assert_eq!(&m[0..2], &[0, 1]);
        assert_eq!(&m[2..8], b"STRING");
        assert_eq!(&m[14..30], b"lumenmesh_status");
        assert_eq!(
            u64::from_be_bytes(m[42..50].try_into().unwrap()),
            body.len() as u64
        );
        assert_eq!(
            u64::from_be_bytes(m[50..58].try_into().unwrap()),
            crc64_ecma182(&body)
        );
        assert_eq!(&m[58 + 4..], b"slices in 3");
    }
}
