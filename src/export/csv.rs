//! `--export csv`: the per-ring table, one row per ring, with the
//! curvature of the centerline through the ring centres.

use std::path::Path;

use glam::DVec3;

use crate::core::error::Result;
use crate::core::files::write_atomic;
use crate::export::surface_checks::check_rings;
use crate::mesh::ringlog::RingSet;

/// Half the base of the stencil of [`centerline_curvature_per_mm`], mm: the
/// curvature at a ring is that of the circle through its centre and the
/// centres at least this far before and after it along the centerline.
/// Over neighbouring rings (1 mm apart) a centre error of δ gives a
/// curvature error of about 2δ/h², h the ring spacing: 0.1 /mm for δ =
/// 0.05 mm, three times the curvature of the urethra phantom's bend; over
/// ±5 mm it is 0.004 /mm, while a bend of radius ≥ 15 mm is still resolved.
pub const CURVATURE_HALF_BASE_MM: f64 = 5.0;

/// The columns of [`write_csv`], in order.
pub const CSV_COLUMNS: [&str; 12] = [
    "index",
    "arc_length_mm",
    "center_x_mm",
    "center_y_mm",
    "center_z_mm",
    "area_mm2",
    "perimeter_mm",
    "equivalent_diameter_mm",
    "min_diameter_mm",
    "max_diameter_mm",
    "curvature_per_mm",
    "cut_by_border",
];
/// The (unsigned) curvature of the centerline through `centers` at each of
/// them, 1/mm: the Menger curvature `2 |a × b| / (|a| |b| |a + b|)` of the
/// circle through the centre and the nearest centres at least
/// `half_base_mm` before and after it (along the polyline of the centres).
/// Exact on a circular arc whatever the spacing; a straight stretch gives
/// 0. `None` where the stencil does not fit — the ends, within
/// `half_base_mm` of the first or last centre — or is degenerate.
pub fn centerline_curvature_per_mm(centers: &[DVec3], half_base_mm: f64) -> Vec<Option<f64>> {
    let mut s = Vec::with_capacity(centers.len()); // dynamic allocation: once per export
    let mut acc = 0.0;
    for (k, c) in centers.iter().enumerate() {
        if k > 0 {
            acc += (*c - centers[k - 1]).length();
        }
        s.push(acc);
    }
    // a tolerance, so that rings exactly `half_base_mm` apart qualify
    let h = half_base_mm - 1e-9 * (1.0 + half_base_mm.abs());
    (0..centers.len())
        .map(|r| {
            let before = s[..r].partition_point(|&x| s[r] - x >= h);
            let a = before.checked_sub(1)?;
            let b = r + 1 + s[r + 1..].partition_point(|&x| x - s[r] < h);
            let c = *centers.get(b)?;
            let (u, v) = (centers[r] - centers[a], c - centers[r]);
            let den = u.length() * v.length() * (c - centers[a]).length();
            (den > 0.0).then(|| 2.0 * u.cross(v).length() / den)
        })
        .collect()
}

/// Writes the per-ring table (`.csv`): a header of [`CSV_COLUMNS`], then one
/// row per ring, numbers in full precision. `curvature_per_mm` is
/// [`centerline_curvature_per_mm`] over the ring centres with
/// [`CURVATURE_HALF_BASE_MM`], empty where it is not defined (within that
/// distance of either end); `cut_by_border` is 1 for a ring closed along
/// the image border (the part the image shows), else 0. No ring: the
/// header alone.
pub fn write_csv(set: &RingSet, path: &Path) -> Result<()> {
    if !set.rings.is_empty() {
        check_rings(set, path)?;
    }
    let centers: Vec<DVec3> = set
        .rings
        .iter()
        .map(|l| DVec3::from_array(l.ring.center))
        .collect();
    let curvature = centerline_curvature_per_mm(&centers, CURVATURE_HALF_BASE_MM);
    write_atomic(path, |w| {
        writeln!(w, "{}", CSV_COLUMNS.join(","))?;
        for (l, k) in set.rings.iter().zip(&curvature) {
            let r = &l.ring;
            let k = k.map_or(String::new(), |k| k.to_string());
            writeln!(
                w,
                "{},{},{},{},{},{},{},{},{},{},{k},{}",
                r.index,
                r.arc_length_mm,
                r.center[0],
                r.center[1],
                r.center[2],
                r.area_mm2,
                r.perimeter_mm,
                r.equivalent_diameter_mm,
                r.min_diameter_mm,
                r.max_diameter_mm,
                r.cut_by_border as u8
            )?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::surface_fixture::{cylinder, read, refusal, ring, write_to_temp};

    #[test]
    fn csv_has_one_row_per_ring_in_full_precision() {
        let (m, n) = (14, 6);
        let set = cylinder(m, n);
        let (_dir, path) = write_to_temp(write_csv, &set, "rings.csv");
        let text = read(&path);
        let mut lines = text.lines();
        let head: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(head, CSV_COLUMNS);
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), m);
        let col = |name: &str| CSV_COLUMNS.iter().position(|c| *c == name).unwrap();
        for (r, row) in rows.iter().enumerate() {
            let e = &set.rings[r].ring;
            assert_eq!(row.len(), CSV_COLUMNS.len());
            assert_eq!(row[col("index")], r.to_string());
            let area: f64 = row[col("area_mm2")].parse().unwrap();
            assert_eq!(area, e.area_mm2, "area read back exactly");
            let p: f64 = row[col("perimeter_mm")].parse().unwrap();
            assert_eq!(p, e.perimeter_mm, "a value with no short decimal, exact");
            let cz: f64 = row[col("center_z_mm")].parse().unwrap();
            assert_eq!(cz, e.center[2]);
            assert_eq!(row[col("cut_by_border")], if r == 1 { "1" } else { "0" });
            // a straight centerline: 0 inside, empty within 5 mm of the ends
            let k = row[col("curvature_per_mm")];
            if r < 5 || r + 5 >= m {
                assert_eq!(k, "", "ring {r}");
            } else {
                assert_eq!(k.parse::<f64>().unwrap(), 0.0, "ring {r}");
            }
        }
        // no ring: the header alone
        let empty = RingSet {
            nodes_per_ring: n,
            rings: Vec::new(),
        };
        write_csv(&empty, &path).unwrap();
        assert_eq!(read(&path), format!("{}\n", CSV_COLUMNS.join(",")));
    }

    #[test]
    fn curvature_of_a_circular_arc_is_one_over_its_radius() {
        let bend_mm = 20.0;
        // centres 0.8 mm apart along the arc, then unevenly spaced
        let arc: Vec<DVec3> = (0..60)
            .map(|k| {
                let t = 0.8 * k as f64 / bend_mm + 0.01 * (k as f64 * 1.7).sin();
                DVec3::new(bend_mm * t.cos(), 2.0, bend_mm * t.sin())
            })
            .collect();
        let k = centerline_curvature_per_mm(&arc, CURVATURE_HALF_BASE_MM);
        let defined: Vec<f64> = k.iter().flatten().copied().collect();
        assert!(defined.len() > 40);
        for v in &defined {
            assert!((v - 1.0 / bend_mm).abs() < 1e-9, "{v}");
        }
        assert!(k[0].is_none() && k[59].is_none(), "ends undefined");
        // neighbours only (a half base below the spacing): also exact
        let k1 = centerline_curvature_per_mm(&arc, 0.1);
        assert!(k1[0].is_none() && k1[59].is_none());
        assert!(
            k1[1..59]
                .iter()
                .all(|v| (v.unwrap() - 1.0 / bend_mm).abs() < 1e-9)
        );
        // the CSV: the bend of a tube of rings along the arc
        let n = 8;
        let set = RingSet {
            nodes_per_ring: n,
            rings: arc
                .iter()
                .enumerate()
                .map(|(r, c)| {
                    let t = c.z.atan2(c.x);
                    let tangent = DVec3::new(-t.sin(), 0.0, t.cos());
                    ring(r, *c, DVec3::Y.cross(tangent), DVec3::Y, n, r as f64)
                })
                .collect(),
        };
        let (_dir, path) = write_to_temp(write_csv, &set, "rings.csv");
        let kc = CSV_COLUMNS
            .iter()
            .position(|c| *c == "curvature_per_mm")
            .unwrap();
        let got: Vec<f64> = read(&path)
            .lines()
            .skip(1)
            .filter_map(|l| l.split(',').nth(kc).unwrap().parse().ok())
            .collect();
        assert_eq!(got.len(), defined.len());
        assert!(got.iter().all(|v| (v - 1.0 / bend_mm).abs() < 1e-9));
    }
    #[test]
    fn bad_sets_are_refused_naming_the_file() {
        let mut set = cylinder(3, 6);
        set.rings[0].ring.area_mm2 = f64::INFINITY;
        let e = refusal(write_csv, &set, "rings.csv");
        assert!(e.contains("ring 0: area_mm2 is not finite"), "{e}");
    }
}
