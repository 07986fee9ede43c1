//! The ring log writer: `rings.jsonl` appended and flushed per ring, and
//! what `--resume` recovers from an existing one (every whole line kept, a
//! torn or damaged end cut off). The record itself is
//! [`crate::mesh::ringlog`].

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::core::error::{Error, Result};
use crate::mesh::ringlog::{RingEntry, RingLine, decode_line, encode_line, nodes_crc};

/// The files every run writes into its output folder.
pub const OUTPUT_FILES: [&str; 5] = [
    "mesh.vtk",
    "mesh.stl",
    "centerline.vtk",
    "report.json",
    "rings.jsonl",
];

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::ringlog::tests::ring;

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
