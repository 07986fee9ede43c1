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
//! The sink appends each ring to a shared list of what is new (cheap); a
//! broadcaster thread moves that into its own copy of the whole surface,
//! so the lock the sink shares with it is held for the new rings only,
//! never for an encoding that grows with the mesh; it then encodes a fresh
//! snapshot, outside the lock, at most `viewer.max_hz` times a second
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

/// CRC-64 ECMA-182's polynomial.
const CRC64_POLY: u64 = 0x42F0_E1EB_A9EA_3693;

/// The byte-at-a-time table of CRC-64 ECMA-182 (not reflected).
const CRC64_TABLE: [u64; 256] = {
    let mut t = [0u64; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u64) << 56;
        let mut k = 0;
        while k < 8 {
            crc = if crc & (1 << 63) != 0 {
                (crc << 1) ^ CRC64_POLY
            } else {
                crc << 1
            };
            k += 1;
        }
        t[i] = crc;
        i += 1;
    }
    t
};

/// CRC-64 ECMA-182 (polynomial 0x42F0E1EBA9EA3693, not reflected, initial
/// value 0, no final xor), as OpenIGTLink checks its bodies.
pub fn crc64_ecma182(data: &[u8]) -> u64 {
    data.iter().fold(0u64, |crc, &b| {
        CRC64_TABLE[((crc >> 56) as u8 ^ b) as usize] ^ (crc << 8)
    })
}

/// A whole OpenIGTLink (version 1 header) message of `kind` for `device`.
#[cfg(test)]
pub fn message(kind: &str, device: &str, body: &[u8]) -> Vec<u8> {
    let mut m = Vec::with_capacity(58 + body.len());
    push_message(&mut m, kind, device, |b| b.extend_from_slice(body));
    m
}

/// Appends to `m` a whole message of `kind` for `device` whose body
/// `body` writes straight after the header (its size and CRC are then
/// filled in): no copy of the body.
fn push_message(m: &mut Vec<u8>, kind: &str, device: &str, body: impl FnOnce(&mut Vec<u8>)) {
    let start = m.len();
    m.extend_from_slice(&1u16.to_be_bytes());
    let field = |s: &str, n: usize, m: &mut Vec<u8>| {
        let mut b = s.as_bytes()[..s.len().min(n)].to_vec();
        b.resize(n, 0);
        m.extend_from_slice(&b);
    };
    field(kind, 12, m);
    field(device, 20, m);
    // time stamp: seconds since 1970 in the high 32 bits, the fraction in
    // the low 32
    let t = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .unwrap_or_default();
    let frac = ((t.subsec_nanos() as u64) << 32) / 1_000_000_000;
    m.extend_from_slice(&((t.as_secs() << 32) | frac).to_be_bytes());
    // body size and CRC, filled in once the body is written
    m.extend_from_slice(&[0; 16]);
    let at = m.len();
    body(m);
    let size = (m.len() - at) as u64;
    let crc = crc64_ecma182(&m[at..]);
    m[start + 42..start + 50].copy_from_slice(&size.to_be_bytes());
    m[start + 50..start + 58].copy_from_slice(&crc.to_be_bytes());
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

/// What the sink appended since the broadcaster last took it (the rings'
/// points, areas and centres), and the status text.
#[derive(Default)]
struct Shared {
    points: Vec<[f32; 3]>,
    area: Vec<f32>,
    centres: Vec<[f32; 3]>,
    status: String,
    /// Bumped on every change: the broadcaster encodes only what changed.
    version: u64,
}

/// The whole surface so far: the broadcaster's own, encoded outside the
/// lock.
#[derive(Default)]
struct Surface {
    nodes_per_ring: usize,
    points: Vec<[f32; 3]>,
    area: Vec<f32>,
    centres: Vec<[f32; 3]>,
    status: String,
}

impl Surface {
    /// Moves what is new in `s` into this surface; whether it changed
    /// since version `seen` (which it then becomes).
    fn take_new(&mut self, s: &mut Shared, seen: &mut u64) -> bool {
        if s.version == *seen {
            return false;
        }
        *seen = s.version;
        self.points.append(&mut s.points);
        self.area.append(&mut s.area);
        self.centres.append(&mut s.centres);
        if self.status != s.status {
            self.status.clone_from(&s.status);
        }
        true
    }
}

/// One client's slot: the latest snapshot not yet written.
struct Client {
    slot: Mutex<Option<Arc<Vec<u8>>>>,
    ready: Condvar,
    gone: AtomicBool,
    /// A snapshot is being written.
    writing: AtomicBool,
    /// Its last snapshot was replaced before it took it: it is not
    /// reading (the end does not wait for it).
    stalled: AtomicBool,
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
    shared: Arc<Mutex<Shared>>,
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
        crate::stream::metrics::warn_if_open(
            "--igtl",
            &address,
            "OpenIGTLink has no authentication",
        );
        let address = listener.local_addr().map_or(address, |a| a.to_string());
        listener
            .set_nonblocking(true)
            .map_err(|e| Error::Config(format!("--igtl {address}: {e}")))?;
        let shared = Arc::new(Mutex::new(Shared::default()));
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
            let (shared, stop, clients, latest, counters) = (
                shared.clone(),
                stop.clone(),
                clients.clone(),
                latest.clone(),
                counters.clone(),
            );
            let period = Duration::from_secs_f64(1.0 / max_hz.max(0.01));
            threads.push(std::thread::spawn(move || {
                let whole = Surface {
                    nodes_per_ring,
                    ..Surface::default()
                };
                broadcast_loop(whole, &shared, &stop, &clients, &latest, &counters, period)
            }));
        }
        Ok(IgtlServer {
            shared,
            stop,
            threads,
            counters,
            clients,
            address,
        })
    }

    /// A ring is out: its nodes and centre (output frame, mm) and area.
    pub fn add_ring(&self, nodes: &[[f64; 3]], centre: [f64; 3], area_mm2: f64) {
        if let Ok(mut s) = self.shared.lock() {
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
        if let Ok(mut s) = self.shared.lock()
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
            t.thread().unpark();
            let _ = t.join();
        }
        let t0 = Instant::now();
        loop {
            let pending = self.clients.lock().is_ok_and(|cs| {
                cs.iter().any(|c| {
                    !c.gone.load(Ordering::Relaxed)
                        && !c.stalled.load(Ordering::Relaxed)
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

/// [`push_surface_body`] as a buffer of its own.
#[cfg(test)]
pub fn surface_body(points: &[[f32; 3]], n: usize, area: &[f32]) -> Vec<u8> {
    let mut b = Vec::with_capacity(surface_body_len(points.len(), n, area.len()));
    push_surface_body(&mut b, points, n, area);
    b
}

/// The size of the surface body of `points` points, `n` a ring, and
/// `areas` areas.
fn surface_body_len(points: usize, n: usize, areas: usize) -> usize {
    let quads = (points / n.max(1)).saturating_sub(1) * n.max(1);
    40 + 12 * points + 20 * quads + 16 + 4 * areas
}

/// Appends to `b` the POLYDATA body of the quad surface of `points` (`n`
/// nodes a ring, ring after ring): a quad per ring pair and node, written
/// straight into the buffer (no cell lists: the snapshot is encoded
/// several times a second beside the pipeline), and per-point `area`.
fn push_surface_body(b: &mut Vec<u8>, points: &[[f32; 3]], n: usize, area: &[f32]) {
    let n = n.max(1);
    let rings = points.len() / n;
    let quads = rings.saturating_sub(1) * n;
    let u32s = |v: usize, b: &mut Vec<u8>| b.extend_from_slice(&(v as u32).to_be_bytes());
    for v in [points.len(), 0, 0, 0, 0, quads, 20 * quads, 0, 0, 1] {
        u32s(v, b);
    }
    for p in points {
        for v in p {
            b.extend_from_slice(&v.to_be_bytes());
        }
    }
    for r in 0..rings.saturating_sub(1) {
        for i in 0..n {
            let (a, c) = (r * n + i, r * n + (i + 1) % n);
            for v in [4, a, c, c + n, a + n] {
                u32s(v, b);
            }
        }
    }
    b.push(0x00); // POINT_DATA scalars
    b.push(1);
    u32s(area.len(), b);
    b.extend_from_slice(b"area_mm2\0\0"); // name, padded to an even length
    for v in area {
        b.extend_from_slice(&v.to_be_bytes());
    }
}

/// The snapshot of `s`: the surface, the centre line and the status, one
/// buffer of three messages, written into `out` (emptied first, then
/// grown to the snapshot's size: an old snapshot's buffer no client holds
/// any more, which the allocator can grow in place, instead of three
/// fresh ones).
fn snapshot_into(s: &Surface, out: &mut Vec<u8>) {
    let line: Vec<Vec<u32>> = if s.centres.len() >= 2 {
        vec![(0..s.centres.len() as u32).collect()]
    } else {
        Vec::new()
    };
    let centreline = polydata_body(&s.centres, &line, &[], &[]);
    let status = string_body(&s.status);
    let len = 3 * 58
        + surface_body_len(s.points.len(), s.nodes_per_ring, s.area.len())
        + centreline.len()
        + status.len();
    out.clear();
    out.reserve_exact(len);
    push_message(out, "POLYDATA", "lumenmesh_surface", |b| {
        push_surface_body(b, &s.points, s.nodes_per_ring, &s.area)
    });
    push_message(out, "POLYDATA", "lumenmesh_centerline", |b| {
        b.extend_from_slice(&centreline)
    });
    push_message(out, "STRING", "lumenmesh_status", |b| {
        b.extend_from_slice(&status)
    });
}

/// The buffers of the snapshots the broadcaster made and someone still
/// holds (a client's slot or writer, the late clients' latest one).
#[derive(Default)]
struct Buffers {
    made: Vec<Arc<Vec<u8>>>,
}

impl Buffers {
    /// The snapshot of `s`, in the largest buffer of an old snapshot no
    /// one holds any more (else a new one); the other such buffers are
    /// let go, so that no more are kept than are held, and one.
    fn snapshot(&mut self, s: &Surface) -> Arc<Vec<u8>> {
        let (held, free): (Vec<_>, Vec<_>) = std::mem::take(&mut self.made)
            .into_iter()
            .partition(|a| Arc::strong_count(a) > 1);
        self.made = held;
        let mut buf = free
            .into_iter()
            .max_by_key(|a| a.capacity())
            .and_then(|a| Arc::try_unwrap(a).ok())
            .unwrap_or_default();
        snapshot_into(s, &mut buf);
        let snap = Arc::new(buf);
        self.made.push(snap.clone());
        snap
    }
}

/// Hands `snap` to every client (replacing what it had not taken).
fn publish(clients: &Mutex<Vec<Arc<Client>>>, snap: &Arc<Vec<u8>>, counters: &[AtomicU64; 3]) {
    counters[1].fetch_add(1, Ordering::Relaxed);
    if let Ok(mut cs) = clients.lock() {
        cs.retain(|c| !c.gone.load(Ordering::Relaxed));
        for c in cs.iter() {
            if let Ok(mut slot) = c.slot.lock() {
                let replaced = slot.replace(snap.clone()).is_some();
                if replaced {
                    counters[2].fetch_add(1, Ordering::Relaxed);
                }
                c.stalled.store(replaced, Ordering::Relaxed);
                c.ready.notify_one();
            }
        }
    }
}

fn broadcast_loop(
    mut whole: Surface,
    shared: &Mutex<Shared>,
    stop: &AtomicBool,
    clients: &Mutex<Vec<Arc<Client>>>,
    latest: &Mutex<Option<Arc<Vec<u8>>>>,
    counters: &[AtomicU64; 3],
    period: Duration,
) {
    let mut seen = 0;
    let mut buffers = Buffers::default();
    loop {
        let last_round = stop.load(Ordering::Relaxed);
        // the lock held for the move of what is new, the encoding after it
        let changed = shared
            .lock()
            .is_ok_and(|mut s| whole.take_new(&mut s, &mut seen));
        if changed && !whole.points.is_empty() {
            let snap = buffers.snapshot(&whole);
            if let Ok(mut l) = latest.lock() {
                *l = Some(snap.clone());
            }
            publish(clients, &snap, counters);
        }
        if last_round {
            return;
        }
        // woken early by `finish` for the last round
        std::thread::park_timeout(period);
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
                    stalled: AtomicBool::new(false),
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

    /// The surface written straight equals the generic body of the same
    /// quads (the library-checked encoder, `tests/igtl/check_igtl.sh`).
    #[test]
    fn the_direct_surface_body_is_the_generic_one() {
        let n = 4;
        let points: Vec<[f32; 3]> = (0..12).map(|k| [k as f32, 0.5 * k as f32, 1.0]).collect();
        let area: Vec<f32> = (0..12).map(|k| (k / n) as f32 + 2.0).collect();
        let quads: Vec<Vec<u32>> = (0..2)
            .flat_map(|r| {
                (0..n).map(move |i| {
                    let (a, c) = ((r * n + i) as u32, (r * n + (i + 1) % n) as u32);
                    vec![a, c, c + n as u32, a + n as u32]
                })
            })
            .collect();
        assert_eq!(
            surface_body(&points, n, &area),
            polydata_body(&points, &[], &quads, &[("area_mm2", &area)])
        );
    }

    /// Every message a client read, as (type, device, body).
    fn read_messages(mut stream: TcpStream) -> Vec<(String, String, Vec<u8>)> {
        use std::io::Read;
        let mut all = Vec::new();
        stream.read_to_end(&mut all).unwrap();
        let mut out = Vec::new();
        let mut at = 0;
        while at + 58 <= all.len() {
            let text = |r: std::ops::Range<usize>| {
                String::from_utf8_lossy(&all[r])
                    .trim_end_matches('\0')
                    .to_string()
            };
            let size = u64::from_be_bytes(all[at + 42..at + 50].try_into().unwrap()) as usize;
            let crc = u64::from_be_bytes(all[at + 50..at + 58].try_into().unwrap());
            let body = all[at + 58..at + 58 + size].to_vec();
            assert_eq!(
                crc64_ecma182(&body),
                crc,
                "the CRC of message {}",
                out.len()
            );
            out.push((text(at + 2..at + 14), text(at + 14..at + 34), body));
            at += 58 + size;
        }
        assert_eq!(at, all.len(), "a torn message at the end");
        out
    }

    /// A snapshot goes into the buffer of one no one holds any more, and
    /// no more buffers are kept than are held, and the new one.
    #[test]
    fn a_snapshot_reuses_a_buffer_let_go_and_keeps_no_spare() {
        let mut surface = Surface {
            nodes_per_ring: 2,
            points: vec![[1.0, 2.0, 3.0]; 4],
            area: vec![1.0; 4],
            centres: vec![[0.0; 3]; 2],
            status: "rings out 2".into(),
        };
        let mut buffers = Buffers::default();
        let a = buffers.snapshot(&surface);
        let b = buffers.snapshot(&surface);
        assert_eq!(buffers.made.len(), 2, "both held");
        let (at_a, at_b) = (a.as_ptr(), b.as_ptr());
        drop((a, b));
        let c = buffers.snapshot(&surface);
        assert!(
            c.as_ptr() == at_a || c.as_ptr() == at_b,
            "a buffer let go is used again"
        );
        assert_eq!(buffers.made.len(), 1, "the other one is not kept");
        // a grown surface, in the buffer let go (grown in its turn)
        drop(c);
        surface.points.extend([[4.0, 5.0, 6.0]; 2]);
        surface.area.extend([2.0; 2]);
        let c = buffers.snapshot(&surface);
        assert_eq!(buffers.made.len(), 1);
        // and it is the snapshot of the grown surface, as a fresh one is
        let mut fresh = Vec::new();
        snapshot_into(&surface, &mut fresh);
        let skip_stamps = |m: &[u8]| {
            let mut at = 0;
            let mut out = Vec::new();
            while at < m.len() {
                let size = u64::from_be_bytes(m[at + 42..at + 50].try_into().unwrap()) as usize;
                out.extend_from_slice(&m[at..at + 34]);
                out.extend_from_slice(&m[at + 42..at + 58 + size]);
                at += 58 + size;
            }
            out
        };
        assert_eq!(skip_stamps(&c), skip_stamps(&fresh));
    }

    /// Rings added over several broadcast rounds (the sink's appends
    /// moved into the broadcaster's own copy each round) reach a client
    /// whole and in order: the last surface holds every ring's points
    /// and areas as added, the last status is the last one set.
    #[test]
    fn the_rings_added_between_rounds_all_reach_a_client_in_order() {
        let n = 4;
        let server = IgtlServer::start("127.0.0.1:0", n, 100.0).unwrap();
        let client = TcpStream::connect(&server.address).unwrap();
        let ring = |k: usize| -> Vec<[f64; 3]> {
            (0..n)
                .map(|i| [k as f64, i as f64, 0.25 * (k * n + i) as f64])
                .collect()
        };
        let rings = 12;
        for k in 0..rings {
            server.add_ring(&ring(k), [k as f64, 0.0, 0.0], 1.0 + k as f64);
            server.set_status(format!("rings out {}", k + 1));
            if k % 4 == 3 {
                std::thread::sleep(Duration::from_millis(40));
            }
        }
        let stats = server.finish(Duration::from_secs(5));
        let msgs = read_messages(client);
        let surfaces: Vec<&Vec<u8>> = msgs
            .iter()
            .filter(|(_, d, _)| d == "lumenmesh_surface")
            .map(|(_, _, b)| b)
            .collect();
        assert!(surfaces.len() >= 2, "{} surfaces", surfaces.len());
        assert_eq!(
            stats.snapshots as usize,
            surfaces.len() + stats.dropped as usize
        );
        let last = surfaces[surfaces.len() - 1];
        let be = |at: usize| u32::from_be_bytes(last[at..at + 4].try_into().unwrap()) as usize;
        assert_eq!(be(0), rings * n, "points");
        for k in 0..rings {
            for (i, p) in ring(k).iter().enumerate() {
                let at = 40 + 12 * (k * n + i);
                for (a, &v) in p.iter().enumerate() {
                    let got =
                        f32::from_be_bytes(last[at + 4 * a..at + 4 * a + 4].try_into().unwrap());
                    assert_eq!(got, v as f32, "ring {k} node {i} axis {a}");
                }
            }
        }
        let quads = be(20);
        assert_eq!(quads, (rings - 1) * n);
        let areas_at = 40 + 12 * rings * n + 20 * quads + 6 + 10;
        for k in 0..rings {
            for i in 0..n {
                let at = areas_at + 4 * (k * n + i);
                let got = f32::from_be_bytes(last[at..at + 4].try_into().unwrap());
                assert_eq!(got, 1.0 + k as f32, "ring {k}'s area");
            }
        }
        let status = msgs
            .iter()
            .rev()
            .find(|(_, d, _)| d == "lumenmesh_status")
            .map(|(_, _, b)| String::from_utf8_lossy(&b[4..]).to_string());
        assert_eq!(status.as_deref(), Some("rings out 12"));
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
