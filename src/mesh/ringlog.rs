//! The ring log's record (`rings.jsonl`: one JSON object per line, closed
//! by a CRC-32 of the rest) and the rings read back from it.

use std::fs::File;
use std::path::Path;

use glam::DVec3;
use serde::Serialize;

use crate::core::error::{Error, Result};
use crate::method::ring::Ring;

fn arr(v: DVec3) -> [f64; 3] {
    v.to_array()
}

/// One ring as written to `report.json` (without its nodes).
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct RingEntry {
    pub index: usize,
    pub center: [f64; 3],
    pub normal: [f64; 3],
    pub area_mm2: f64,
    pub perimeter_mm: f64,
    pub equivalent_diameter_mm: f64,
    pub min_diameter_mm: f64,
    pub max_diameter_mm: f64,
    pub arc_length_mm: f64,
    pub finalized_by_slice: usize,
    pub emitted_ms: f64,
    /// Closed along the image's side border (the lumen runs past the field
    /// of view): the part the image shows.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub cut_by_border: bool,
    /// The 1-D estimate of the pressure drop from the first ring to this
    /// one at `flow.reference_flow_ml_s`, Pa (CONTRACTS §4), as the live
    /// run had it when the ring was logged (0 on the first ring); absent
    /// on a ring the estimate passes over before its first ring (one the
    /// image's border cuts) and in logs written before it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimate_dp_pa: Option<f64>,
}

impl RingEntry {
    pub fn new(r: &Ring) -> Self {
        RingEntry {
            index: r.index,
            center: arr(r.center),
            normal: arr(r.plane.normal),
            area_mm2: r.area_mm2,
            perimeter_mm: r.perimeter_mm,
            equivalent_diameter_mm: r.equivalent_diameter_mm(),
            min_diameter_mm: r.min_diameter_mm,
            max_diameter_mm: r.max_diameter_mm,
            arc_length_mm: r.arc_length_mm,
            finalized_by_slice: r.finalized_by_slice,
            emitted_ms: r.emitted_ms,
            cut_by_border: r.cut_by_border,
            estimate_dp_pa: None,
        }
    }
}

/// One line of `rings.jsonl`: the ring plus its N aligned nodes.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct RingLine {
    #[serde(flatten)]
    pub ring: RingEntry,
    pub nodes: Vec<[f64; 3]>,
}

impl RingLine {
    pub fn new(r: &Ring) -> Self {
        RingLine {
            ring: RingEntry::new(r),
            nodes: r.nodes.iter().map(|p| arr(*p)).collect(),
        }
    }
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
    decode_as(line)
}

/// As [`decode_line`], the ring's figures only: its nodes are checked by
/// the CRC but skipped, not parsed (most of a line's parsing time is its
/// nodes' coordinates).
pub fn decode_entry(line: &str) -> std::result::Result<RingEntry, String> {
    decode_as(line)
}

/// The line, its CRC checked, parsed as `T` (the whole line, or the
/// fields `T` has).
fn decode_as<T: serde::de::DeserializeOwned>(line: &str) -> std::result::Result<T, String> {
    let body = checked_body(line)?;
    serde_json::from_str(&body).map_err(|e| format!("bad ring: {e}"))
}

/// The line's JSON without its `"crc32"` field, once the CRC matches.
fn checked_body(line: &str) -> std::result::Result<String, String> {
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
    Ok(body)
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

/// The first `count` rings of a ring log, one line at a time, each checked.
pub fn log_rings(log: &Path, count: usize) -> Result<impl Iterator<Item = Result<RingLine>> + '_> {
    log_lines(log, count, decode_line)
}

/// As [`log_rings`], the rings' figures without their nodes (each line
/// still checked whole).
pub fn log_entries(
    log: &Path,
    count: usize,
) -> Result<impl Iterator<Item = Result<RingEntry>> + '_> {
    log_lines(log, count, decode_entry)
}

/// The first `count` lines of a ring log, each checked and decoded by
/// `decode` ([`decode_line`] or [`decode_entry`]).
fn log_lines<T: 'static>(
    log: &Path,
    count: usize,
    decode: fn(&str) -> std::result::Result<T, String>,
) -> Result<impl Iterator<Item = Result<T>> + '_> {
    let f = File::open(log).map_err(|e| Error::io(log, e))?;
    Ok(std::io::BufRead::lines(std::io::BufReader::new(f))
        .take(count)
        .map(move |line| {
            let line = line.map_err(|e| Error::io(log, e))?;
            decode(&line).map_err(|e| Error::bad_file(log, format!("bad ring line: {e}")))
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

/// Finished rings' figures by ring index, without their nodes: what the
/// clean-end rules (`mesh::hex::domain::clean_ends`) read, from a whole
/// [`RingSet`] or from only the two ends of a long log.
pub trait RingFigures {
    /// How many rings.
    fn count(&self) -> usize;
    /// Ring `r`'s figures (`r < count()`).
    fn figures(&self, r: usize) -> &RingEntry;
}

impl RingFigures for Vec<RingEntry> {
    fn count(&self) -> usize {
        self.len()
    }
    fn figures(&self, r: usize) -> &RingEntry {
        &self[r]
    }
}

impl RingFigures for RingSet {
    fn count(&self) -> usize {
        self.rings.len()
    }
    fn figures(&self, r: usize) -> &RingEntry {
        &self.rings[r].ring
    }
}

/// A ring log's figures (no nodes) as the clean-end rules and the
/// narrowest clean ring need them, in memory that does not grow with the
/// log: the first and the last [`LogEnds::HELD`] rings, and of the rings
/// between them only the narrowest. The end rules look a few rings in
/// from each end; one that asks for a ring between is answered with a
/// held one, and [`LogEnds::narrowest_in`] then declines to answer: that
/// is the only answer to read from it, so it stays inside the crate
/// (`MinimumArea::of_log`).
#[derive(Debug)]
pub(crate) struct LogEnds {
    count: usize,
    head: Vec<RingEntry>,
    tail: std::collections::VecDeque<RingEntry>,
    /// The first ring between head and tail with the least area.
    middle_min: Option<RingEntry>,
    /// Whether [`RingFigures::figures`] was asked for a ring between.
    asked_between: std::cell::Cell<bool>,
}

impl LogEnds {
    /// Rings held at each end.
    pub(crate) const HELD: usize = 64;

    /// The first `count` rings of a ring log, read through once.
    pub(crate) fn read(log: &Path, count: usize) -> Result<Self> {
        let mut ends = LogEnds {
            count: 0,
            head: Vec::new(),
            tail: std::collections::VecDeque::new(),
            middle_min: None,
            asked_between: std::cell::Cell::new(false),
        };
        for entry in log_entries(log, count)? {
            let entry = entry?;
            ends.count += 1;
            if ends.head.len() < Self::HELD {
                ends.head.push(entry);
                continue;
            }
            ends.tail.push_back(entry);
            if ends.tail.len() > Self::HELD
                && let Some(m) = ends.tail.pop_front()
                && ends
                    .middle_min
                    .as_ref()
                    .is_none_or(|x| m.area_mm2.total_cmp(&x.area_mm2).is_lt())
            {
                ends.middle_min = Some(m);
            }
        }
        Ok(ends)
    }

    /// The first ring of the tail.
    fn tail_from(&self) -> usize {
        self.count - self.tail.len()
    }

    /// The narrowest ring of `a..b` (the first of equally narrow ones),
    /// `None` inside if `a..b` is empty; `None` outside if the held rings
    /// cannot tell: an end rule asked for a ring between head and tail, or
    /// `a..b` starts or ends there.
    pub(crate) fn narrowest_in(&self, a: usize, b: usize) -> Option<Option<&RingEntry>> {
        let between = self.middle_min.is_some();
        if self.asked_between.get() || (between && (a > self.head.len() || b < self.tail_from())) {
            return None;
        }
        let from = self.tail_from();
        let head = self.head.iter().take(b).skip(a);
        let tail = self.tail.iter().skip(a.saturating_sub(from));
        let tail = tail.take(b.saturating_sub(from.max(a)));
        Some(
            head.chain(self.middle_min.as_ref())
                .chain(tail)
                .min_by(|x, y| x.area_mm2.total_cmp(&y.area_mm2)),
        )
    }
}

impl RingFigures for LogEnds {
    fn count(&self) -> usize {
        self.count
    }
    fn figures(&self, r: usize) -> &RingEntry {
        let from = self.tail_from();
        if r < self.head.len() {
            &self.head[r]
        } else if r >= from {
            &self.tail[r - from]
        } else {
            // between head and tail: the head is full
            self.asked_between.set(true);
            &self.head[Self::HELD - 1]
        }
    }
}

/// The finished rings, read back from the ring log: ring `r`, node `i` of
/// the quad surface (CONTRACTS §3), with each ring's figures.
#[derive(Debug)]
pub struct RingSet {
    pub nodes_per_ring: usize,
    pub rings: Vec<RingLine>,
}

impl RingSet {
    /// The first `count` rings of a ring log, each of `n` nodes.
    pub fn from_log(log: &Path, count: usize, n: usize) -> Result<Self> {
        let rings = log_rings_of(log, count, n)?.collect::<Result<Vec<_>>>()?;
        Ok(RingSet {
            nodes_per_ring: n,
            rings,
        })
    }

    /// The rings from the first to the last that is not cut by the image's
    /// border: a CFD domain starts and ends at a whole section (a ring
    /// closed along the border is the part the image shows, flattened).
    pub fn without_cut_ends(&self) -> RingSet {
        let whole = |r: &RingLine| !r.ring.cut_by_border;
        let (first, last) = match (
            self.rings.iter().position(whole),
            self.rings.iter().rposition(whole),
        ) {
            (Some(a), Some(b)) => (a, b + 1),
            // every ring cut (or none): keep them all
            _ => (0, self.rings.len()),
        };
        RingSet {
            nodes_per_ring: self.nodes_per_ring,
            rings: self.rings[first..last].to_vec(),
        }
    }

    /// Node `i` of ring `r`, mm.
    pub fn node(&self, r: usize, i: usize) -> DVec3 {
        DVec3::from_array(self.rings[r].nodes[i])
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::core::geometry::Plane;

    /// A ring of 8 nodes whose figures all differ with `index`.
    pub(crate) fn ring(index: usize) -> Ring {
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
        let entry = decode_entry(&line).expect("whole line");
        assert_eq!(
            serde_json::to_string(&entry).unwrap(),
            serde_json::to_string(&back.ring).unwrap(),
            "the figures alone are those of the whole line"
        );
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
            assert!(decode_entry(&line[..cut]).is_err(), "cut at {cut} accepted");
        }
        // a changed digit is refused
        let bad = line.replacen("28.27", "28.28", 1);
        assert!(decode_line(&bad).unwrap_err().contains("crc32 mismatch"));
        assert!(decode_entry(&bad).unwrap_err().contains("crc32 mismatch"));
    }
}
