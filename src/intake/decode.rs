//! Stored values to lumen membership: the slice types, the threshold's
//! partial-volume ramp, and the lookup table that decodes a slice.

use serde::Deserialize;

use crate::core::membership::{FULL, Threshold};

/// Pixel type of the slice files (little-endian).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Dtype {
    U8,
    U16,
    I16,
}

impl Dtype {
    pub fn bytes(self) -> usize {
        match self {
            Dtype::U8 => 1,
            Dtype::U16 | Dtype::I16 => 2,
        }
    }
}

/// Finest voxel spacing accepted, mm (1 µm). The smoothing's kernels and
/// its window of pending slices grow as σ / spacing: a spacing of 1e-300 mm
/// made the first stage ask for an impossible allocation.
pub const MIN_SPACING_MM: f64 = 1e-3;

/// Distinct non-zero values a 16-bit slice without a threshold may hold and
/// still be a mask (a label map); more are intensities.
pub const MASK_LABELS_MAX: usize = 16;

/// Turns the raw bytes of one slice into lumen membership (0..=255).
///
/// Without a threshold any non-zero value is lumen (a mask). With one, a
/// value `v` has the window's membership ([`Threshold::membership`]: a
/// ramp of `ramp_width` centred on each end, or `lo ≤ v ≤ hi` when
/// `ramp_width` is 0).
#[cfg(test)]
pub fn decode_slice(
    bytes: &[u8],
    dtype: Dtype,
    threshold: Option<Threshold>,
    ramp_width: f64,
    out: &mut [u8],
) {
    Decoder::new(dtype, threshold, ramp_width).decode(bytes, out);
}

/// Membership of every possible stored value, looked up per pixel (built
/// once per series: 256 or 65,536 entries).
#[derive(Debug, Clone)]
pub struct Decoder {
    dtype: Dtype,
    lut: Vec<u8>,
    /// Each stored value's level against the window
    /// ([`Threshold::level`]); none for masks.
    level_lut: Option<Vec<u8>>,
}

/// The lumen membership of one value (see [`Decoder`]: without a
/// threshold any non-zero value is lumen, a mask).
pub fn membership(v: f64, threshold: Option<Threshold>, ramp_width: f64) -> u8 {
    match threshold {
        None => {
            if v != 0.0 {
                FULL
            } else {
                0
            }
        }
        Some(t) => t.membership(v, ramp_width),
    }
}

impl Decoder {
    pub fn new(dtype: Dtype, threshold: Option<Threshold>, ramp_width: f64) -> Self {
        let lut = Self::table(dtype, |v| membership(v, threshold, ramp_width));
        let level_lut = threshold.map(|t| Self::table(dtype, |v| t.level(v)));
        Decoder {
            dtype,
            lut,
            level_lut,
        }
    }

    /// `f` of every stored value, indexed by its raw bits.
    fn table(dtype: Dtype, f: impl Fn(f64) -> u8) -> Vec<u8> {
        match dtype {
            Dtype::U8 => (0..=255u32).map(|v| f(v as f64)).collect(),
            Dtype::U16 => (0..=65535u32).map(|v| f(v as f64)).collect(),
            // index by the raw bits: i16::from_le_bytes of the two bytes
            Dtype::I16 => (0..=65535u32).map(|v| f(v as u16 as i16 as f64)).collect(),
        }
    }

    pub fn decode(&self, bytes: &[u8], out: &mut [u8]) {
        Self::look_up(self.dtype, &self.lut, bytes, out);
    }

    /// Writes each value's level against the window to `out`
    /// ([`Threshold::level`]); `false` (and nothing written) for a mask,
    /// which has no intensities.
    pub fn decode_levels(&self, bytes: &[u8], out: &mut [u8]) -> bool {
        match &self.level_lut {
            Some(lut) => {
                Self::look_up(self.dtype, lut, bytes, out);
                true
            }
            None => false,
        }
    }

    fn look_up(dtype: Dtype, lut: &[u8], bytes: &[u8], out: &mut [u8]) {
        // As arrays, the tables' sizes are known, and so is every index
        // (a byte, two bytes) within them: the loops carry no bounds check.
        match (dtype, lut.try_into(), lut.try_into()) {
            (Dtype::U8, Ok(lut), _) => {
                let lut: &[u8; 256] = lut;
                for (o, &b) in out.iter_mut().zip(bytes) {
                    *o = lut[b as usize];
                }
            }
            (Dtype::U16 | Dtype::I16, _, Ok(lut)) => {
                let lut: &[u8; 65536] = lut;
                for (o, c) in out.iter_mut().zip(bytes.chunks_exact(2)) {
                    *o = lut[u16::from_le_bytes([c[0], c[1]]) as usize];
                }
            }
            _ => unreachable!("Decoder::table makes 256 or 65,536 entries"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::membership::HALF;

    #[test]
    fn membership_of_masks_thresholds_and_ramps() {
        let mut out = [0u8; 4];
        decode_slice(&[0, 1, 255, 7], Dtype::U8, None, 100.0, &mut out);
        assert_eq!(out, [0, FULL, FULL, FULL]);
        let vals: Vec<u8> = [-100i16, 164, 165, 400]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        decode_slice(
            &vals,
            Dtype::I16,
            Some(Threshold::above(165.0)),
            0.0,
            &mut out,
        );
        assert_eq!(out, [0, 0, FULL, FULL]);
        decode_slice(
            &vals,
            Dtype::I16,
            Some(Threshold::above(165.0)),
            100.0,
            &mut out,
        );
        assert_eq!(out[0], 0);
        assert!(out[1] < HALF && out[1] > 100);
        assert!(out[2] >= HALF);
        assert_eq!(out[3], FULL);
        let vals: Vec<u8> = [1000u16, 1189, 1190]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let mut out = [0u8; 3];
        decode_slice(
            &vals,
            Dtype::U16,
            Some(Threshold::above(1189.0)),
            0.0,
            &mut out,
        );
        assert_eq!(out, [0, FULL, FULL]);
        // a window: bone cortex above it is not lumen
        let vals: Vec<u8> = [100i16, 400, 1200]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let window = Threshold::new(150.0, 900.0).ok();
        decode_slice(&vals, Dtype::I16, window, 0.0, &mut out);
        assert_eq!(out, [0, FULL, 0]);
    }
}
