//! Outputs: the ring log (`rings.jsonl`, appended and flushed per ring),
//! `mesh.vtk` (legacy VTK POLYDATA quads), `mesh.stl` (binary, two
//! triangles per quad), `centerline.vtk` (polyline with area and equivalent
//! diameter) and `report.json`. Whole files are written under a temporary
//! name and renamed, so a reader never sees half a file.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::core::error::{Error, Result};
use glam::DVec3;

use crate::stream::report::{RingEntry, RingLine};

/// The files every run writes into its output folder.
pub const OUTPUT_FILES: [&str; 5] = [
    "mesh.vtk",
    "mesh.stl",
    "centerline.vtk",
    "report.json",
    "rings.jsonl",
];

/// Creates the output folder, or explains why it cannot be one.
pub fn prepare_out_dir(dir: &Path) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::bad_file(
            dir,
            "output path exists and is not a folder",
        ));
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))
}

/// Writes a file atomically: `path.tmp`, then rename.
pub fn write_atomic(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let tmp = PathBuf::from(format!("{}.tmp", path.display()));
    let file = File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    let mut w = BufWriter::new(file);
    fill(&mut w).map_err(|e| Error::io(&tmp, e))?;
    let file = w
        .into_inner()
        .map_err(|e| Error::io(&tmp, e.into_error()))?;
    file.sync_all().map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// The field that closes every ring-log line: the CRC-32 (IEEE) of the
/// line's JSON without it, as 8 hex digits.
const CRC_FIELD: &str = ",\"crc32\":\"";

/// One ring-log line (without its newline): the ring's JSON object with a
/// last field `"crc32"` checking the rest, so that a reader tells a whole
/// line from a torn or damaged one. Still one JSON object per line.
pub fn encode_line(line: &RingLine) -> String {
    let body = serde_json::to_string(line).expect("a ring serialises to JSON");
    let crc = crc32fast::hash(body.as_bytes());
    let mut s = body;
    s.pop(); // the closing brace
    s.push_str(CRC_FIELD);
    s.push_str(&format!("{crc:08x}\"}}"));
    s
}

/// Checks and parses one ring-log line (without its newline).
pub fn decode_line(line: &str) -> std::result::Result<RingLine, String> {
    let at = line
        .rfind(CRC_FIELD)
        .ok_or("no crc32 field (torn, damaged, or not a lumenmesh ring log)")?;
    let tail = &line[at + CRC_FIELD.len()..];
    let hex = tail
        .strip_suffix("\"}")
        .filter(|h| h.len() == 8)
        .ok_or("malformed crc32 field")?;
    let want = u32::from_str_radix(hex, 16).map_err(|_| "malformed crc32 field")?;
    let body = format!("{}}}", &line[..at]);
    let got = crc32fast::hash(body.as_bytes());
    if got != want {
        return Err(format!(
            "crc32 mismatch (line says {want:08x}, content gives {got:08x})"
        ));
    }
    serde_json::from_str(&body).map_err(|e| format!("bad ring: {e}"))
}

/// A CRC-32 of a ring's node coordinates (their exact bits): what a resumed
/// run compares its recomputed rings with.
pub fn nodes_crc(nodes: impl IntoIterator<Item = [f64; 3]>) -> u32 {
    let mut h = crc32fast::Hasher::new();
    for p in nodes {
        for x in p {
            h.update(&x.to_le_bytes());
        }
    }
    h.finalize()
}

/// What `--resume` found in an existing ring log.
#[derive(Debug, Default)]
pub struct Recovered {
    /// The complete, checked rings, in order (index 0, 1, …).
    pub entries: Vec<RingEntry>,
    /// [`nodes_crc`] of each of them.
    pub node_crcs: Vec<u32>,
    /// What was cut off the end of the log, if anything: a torn last line
    /// (no newline), or the first damaged line and everything after it.
    pub dropped: Option<String>,
}

/// The append-only ring log, one JSON object per line, flushed per ring.
pub struct RingLog {
    path: PathBuf,
    file: BufWriter<File>,
}

impl RingLog {
    /// Starts a new log (truncating an old one).
    pub fn create(path: &Path) -> Result<Self> {
        let file = File::create(path).map_err(|e| Error::io(path, e))?;
        Ok(RingLog {
            path: path.to_path_buf(),
            file: BufWriter::new(file),
        })
    }

    /// Reopens an existing log to append to it, after reading back every
    /// complete ring. A torn last line, or a damaged line and everything
    /// after it, is cut off (and said so in [`Recovered::dropped`]); rings
    /// must follow each other from index 0. No log: a new one.
    pub fn resume(path: &Path) -> Result<(Self, Recovered)> {
        if !path.exists() {
            return Ok((Self::create(path)?, Recovered::default()));
        }
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let mut rec = Recovered::default();
        let mut good = 0usize; // bytes of whole, checked lines
        let mut rest = &bytes[..];
        let mut line_no = 0;
        while !rest.is_empty() {
            line_no += 1;
            let Some(nl) = rest.iter().position(|&b| b == b'\n') else {
                rec.dropped = Some(format!(
                    "line {line_no}: torn (no final newline, {} bytes)",
                    rest.len()
                ));
                break;
            };
            let text = std::str::from_utf8(&rest[..nl]).map_err(|_| "not UTF-8".to_string());
            let ring = text.and_then(decode_line).and_then(|r| {
                if r.ring.index == rec.entries.len() {
                    Ok(r)
                } else {
                    Err(format!(
                        "ring index {} where {} was due",
                        r.ring.index,
                        rec.entries.len()
                    ))
                }
            });
            match ring {
                Ok(r) => {
                    rec.node_crcs.push(nodes_crc(r.nodes.iter().copied()));
                    rec.entries.push(r.ring);
                    good += nl + 1;
                    rest = &rest[nl + 1..];
                }
                Err(why) => {
                    let after = rest[nl + 1..].iter().filter(|&&b| b == b'\n').count();
                    rec.dropped = Some(format!(
                        "line {line_no}: {why}; dropped with the {after} line(s) after it"
                    ));
                    break;
                }
            }
        }
        let file = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        file.set_len(good as u64).map_err(|e| Error::io(path, e))?;
        file.sync_all().map_err(|e| Error::io(path, e))?;
        let mut file = file;
        std::io::Seek::seek(&mut file, std::io::SeekFrom::End(0))
            .map_err(|e| Error::io(path, e))?;
        Ok((
            RingLog {
                path: path.to_path_buf(),
                file: BufWriter::new(file),
            },
            rec,
        ))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn append(&mut self, ring: &RingLine) -> Result<()> {
        let line = encode_line(ring);
        self.file
            .write_all(line.as_bytes())
            .and_then(|_| self.file.write_all(b"\n"))
            .and_then(|_| self.file.flush())
            .map_err(|e| Error::io(&self.path, e))
    }
}

/// Writes `mesh.vtk` (legacy VTK POLYDATA, quads, mm) and `mesh.stl`
/// (binary, two triangles per quad, normals outward) from the ring log, one
/// line at a time: memory stays bounded however long the study. `rings` is
/// the number of rings the log holds, `n` the nodes per ring.
pub fn write_mesh_from_log(
    log: &Path,
    vtk: &Path,
    stl: &Path,
    rings: usize,
    n: usize,
) -> Result<()> {
    let quads = rings.saturating_sub(1) * n;
    let read = || log_rings_of(log, rings, n);
    let parse = |r: Result<RingLine>| -> Result<Vec<[f64; 3]>> { Ok(r?.nodes) };
    write_atomic(vtk, |w| {
        writeln!(w, "# vtk DataFile Version 3.0")?;
        writeln!(w, "lumenmesh quad mesh ({rings} rings x {n} nodes, mm)")?;
        writeln!(w, "ASCII\nDATASET POLYDATA")?;
        writeln!(w, "POINTS {} double", rings * n)?;
        for line in read().map_err(std::io::Error::other)? {
            for v in parse(line).map_err(std::io::Error::other)? {
                writeln!(w, "{:.9} {:.9} {:.9}", v[0], v[1], v[2])?;
            }
        }
        writeln!(w, "POLYGONS {} {}", quads, quads * 5)?;
        for r in 1..rings {
            for i in 0..n {
                let (a, b) = ((r - 1) * n, r * n);
                writeln!(
                    w,
                    "4 {} {} {} {}",
                    a + i,
                    a + (i + 1) % n,
                    b + (i + 1) % n,
                    b + i
                )?;
            }
        }
        Ok(())
    })?;
    write_atomic(stl, |w| {
        let mut header = [0u8; 80];
        let text = b"lumenmesh binary STL, mm";
        header[..text.len()].copy_from_slice(text);
        w.write_all(&header)?;
        w.write_all(&((2 * quads) as u32).to_le_bytes())?;
        let mut prev: Option<Vec<DVec3>> = None;
        for line in read().map_err(std::io::Error::other)? {
            let cur: Vec<DVec3> = parse(line)
                .map_err(std::io::Error::other)?
                .into_iter()
                .map(DVec3::from_array)
                .collect();
            if let Some(p) = &prev {
                for i in 0..n {
                    // quad (r-1,i) (r-1,i+1) (r,i+1) (r,i) as two triangles
                    let q = [p[i], p[(i + 1) % n], cur[(i + 1) % n], cur[i]];
                    for t in [[q[0], q[1], q[2]], [q[0], q[2], q[3]]] {
                        let nrm = (t[1] - t[0]).cross(t[2] - t[0]).normalize_or_zero();
                        for v in [nrm, t[0], t[1], t[2]] {
                            for x in [v.x, v.y, v.z] {
                                w.write_all(&(x as f32).to_le_bytes())?;
                            }
                        }
                        w.write_all(&[0, 0])?;
                    }
                }
            }
            prev = Some(cur);
        }
        Ok(())
    })
}

/// The first `count` rings of a ring log, one line at a time, each checked.
pub fn log_rings(log: &Path, count: usize) -> Result<impl Iterator<Item = Result<RingLine>> + '_> {
    let f = File::open(log).map_err(|e| Error::io(log, e))?;
    Ok(std::io::BufRead::lines(std::io::BufReader::new(f))
        .take(count)
        .map(move |line| {
            let line = line.map_err(|e| Error::io(log, e))?;
            decode_line(&line).map_err(|e| Error::bad_file(log, format!("bad ring line: {e}")))
        }))
}

/// As [`log_rings`], each ring checked to hold `n` nodes.
pub fn log_rings_of(
    log: &Path,
    count: usize,
    n: usize,
) -> Result<impl Iterator<Item = Result<RingLine>> + '_> {
    Ok(log_rings(log, count)?.map(move |r| {
        let r = r?;
        if r.nodes.len() != n {
            return Err(Error::bad_file(
                log,
                format!(
                    "ring {} has {} nodes, expected {n}",
                    r.ring.index,
                    r.nodes.len()
                ),
            ));
        }
        Ok(r)
    }))
}

/// The centerline through the ring centres, with area and equivalent
/// diameter as point data: from the first `count` rings of the ring log,
/// streamed (memory independent of the study's length).
pub fn write_centerline_vtk(path: &Path, log: &Path, count: usize) -> Result<()> {
    let each = |w: &mut dyn Write, f: &dyn Fn(&RingEntry) -> String| -> std::io::Result<()> {
        for r in log_rings(log, count).map_err(std::io::Error::other)? {
            let r = r.map_err(std::io::Error::other)?;
            writeln!(w, "{}", f(&r.ring))?;
        }
        Ok(())
    };
    write_atomic(path, |w| {
        writeln!(w, "# vtk DataFile Version 3.0")?;
        writeln!(w, "lumenmesh centerline (ring centres, mm)")?;
        writeln!(w, "ASCII\nDATASET POLYDATA")?;
        writeln!(w, "POINTS {count} double")?;
        each(w, &|r| {
            format!("{:.9} {:.9} {:.9}", r.center[0], r.center[1], r.center[2])
        })?;
        writeln!(w, "LINES 1 {}", count + 1)?;
        write!(w, "{count}")?;
        for k in 0..count {
            write!(w, " {k}")?;
        }
        writeln!(w)?;
        writeln!(w, "POINT_DATA {count}")?;
        writeln!(w, "SCALARS area_mm2 double 1\nLOOKUP_TABLE default")?;
        each(w, &|r| format!("{:.9}", r.area_mm2))?;
        writeln!(
            w,
            "SCALARS equivalent_diameter_mm double 1\nLOOKUP_TABLE default"
        )?;
        each(w, &|r| format!("{:.9}", r.equivalent_diameter_mm))?;
        Ok(())
    })
}

/// Any serialisable value as pretty JSON, atomically (streamed: no copy of
/// the whole text in memory).
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    write_atomic(path, |w| {
        serde_json::to_writer_pretty(w, value).map_err(std::io::Error::other)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::method::ring::Ring;
    use crate::method::section::Plane;

    fn ring(index: usize) -> Ring {
        let nodes: Vec<DVec3> = (0..8)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 8.0 + 0.1 * index as f64;
                DVec3::new(
                    3.0 * a.cos() + 1e-13,
                    3.0 * a.sin() / 3.0,
                    index as f64 * 0.7,
                )
            })
            .collect();
        Ring {
            index,
            plane: Plane {
                origin: DVec3::new(0.0, 0.0, index as f64),
                normal: DVec3::Z,
                e1: DVec3::X,
                e2: DVec3::Y,
            },
            nodes,
            center: DVec3::new(0.1, -0.2, index as f64),
            area_mm2: 28.27,
            perimeter_mm: 18.85,
            min_diameter_mm: 5.9,
            max_diameter_mm: 6.1,
            arc_length_mm: index as f64,
            finalized_by_slice: index + 3,
            emitted_ms: 1.5 * index as f64,
            cut_by_border: index == 2,
        }
    }

    #[test]
    fn a_line_round_trips_exactly_and_any_damage_is_caught() {
        let r = ring(4);
        let line = encode_line(&RingLine::new(&r));
        // the check field is the CRC-32 of the line's JSON without it
        let body = format!("{}}}", &line[..line.rfind(",\"crc32\"").unwrap()]);
        assert!(line.ends_with(&format!(
            "\"crc32\":\"{:08x}\"}}",
            crc32fast::hash(body.as_bytes())
        )));
        let back = decode_line(&line).expect("whole line");
        let want: Vec<[f64; 3]> = r.nodes.iter().map(|p| p.to_array()).collect();
        assert_eq!(
            back.nodes, want,
            "node coordinates exact after the round trip"
        );
        assert_eq!(back.ring.index, 4);
        // still one JSON object per line, with its check as a field
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        assert!(v["crc32"].is_string() && v["nodes"].is_array());
        // every truncation is refused
        for cut in 1..line.len() {
            assert!(decode_line(&line[..cut]).is_err(), "cut at {cut} accepted");
        }
        // a changed digit is refused
        let bad = line.replacen("28.27", "28.28", 1);
        assert!(decode_line(&bad).unwrap_err().contains("crc32 mismatch"));
    }

    #[test]
    fn resume_keeps_complete_rings_and_cuts_a_torn_or_damaged_end() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rings.jsonl");
        let mut log = RingLog::create(&path).unwrap();
        for k in 0..5 {
            log.append(&RingLine::new(&ring(k))).unwrap();
        }
        drop(log);
        let whole = std::fs::read_to_string(&path).unwrap();

        // a torn last line
        std::fs::write(&path, format!("{whole}{{\"index\":5,\"cen")).unwrap();
        let (mut log, rec) = RingLog::resume(&path).unwrap();
        assert_eq!(rec.entries.len(), 5);
        assert!(rec.dropped.as_deref().unwrap().contains("torn"));
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            whole,
            "torn line cut"
        );
        log.append(&RingLine::new(&ring(5))).unwrap();
        drop(log);
        let (_, rec) = RingLog::resume(&path).unwrap();
        assert_eq!(rec.entries.len(), 6);
        assert!(rec.dropped.is_none());
        // the CRC-32 of the nodes' little-endian bytes, computed here anew
        let bytes: Vec<u8> = ring(5)
            .nodes
            .iter()
            .flat_map(|p| [p.x, p.y, p.z])
            .flat_map(f64::to_le_bytes)
            .collect();
        assert_eq!(rec.node_crcs[5], crc32fast::hash(&bytes));
        assert_ne!(rec.node_crcs[5], rec.node_crcs[4]);

        // a damaged line in the middle: it and the rest are cut
        let lines: Vec<&str> = whole.lines().collect();
        let damaged = format!(
            "{}\n{}\n{}\n{}\n",
            lines[0],
            lines[1],
            lines[2].replacen("18.85", "18.95", 1),
            lines[3]
        );
        std::fs::write(&path, &damaged).unwrap();
        let (_, rec) = RingLog::resume(&path).unwrap();
        assert_eq!(rec.entries.len(), 2);
        let d = rec.dropped.unwrap();
        assert!(d.contains("line 3") && d.contains("1 line(s) after"), "{d}");

        // a ring out of order is damage too
        std::fs::write(&path, format!("{}\n{}\n", lines[0], lines[2])).unwrap();
        let (_, rec) = RingLog::resume(&path).unwrap();
        assert_eq!(rec.entries.len(), 1);
        assert!(
            rec.dropped
                .unwrap()
                .contains("ring index 2 where 1 was due")
        );

        // no log yet: a fresh one
        let fresh = dir.path().join("none.jsonl");
        let (_, rec) = RingLog::resume(&fresh).unwrap();
        assert!(rec.entries.is_empty() && fresh.is_file());
    }
}
