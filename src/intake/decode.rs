//! Stored values to lumen membership: the slice types, the threshold's
//! partial-volume ramp, and the lookup table that decodes a slice.

use serde::Deserialize;

use crate::core::membership::{FULL, HALF, Threshold};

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
///
/// A 16-bit series with a threshold is decoded by integer arithmetic
/// instead, sixteen values at a time ([`Ramp16`]), where that arithmetic
/// gives the table's value for every one of the 65,536 stored values
/// (checked when the decoder is built; otherwise the table serves).
#[derive(Debug, Clone)]
pub struct Decoder {
    dtype: Dtype,
    lut: Vec<u8>,
    /// The arithmetic form of `lut` (16-bit, with a threshold).
    ramp: Option<Ramp16>,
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
        let ramp = threshold
            .and_then(|t| Ramp16::new(dtype, t, ramp_width))
            .filter(|r| r.matches(&lut));
        Decoder {
            dtype,
            lut,
            ramp,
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
        match self.ramp {
            Some(r) => r.decode(bytes, out),
            None => Self::look_up(self.dtype, &self.lut, bytes, out),
        }
    }

    /// [`Decoder::decode`] by the table alone (what the arithmetic form
    /// is held equal to, and its benchmark's baseline).
    pub fn decode_by_table(&self, bytes: &[u8], out: &mut [u8]) {
        Self::look_up(self.dtype, &self.lut, bytes, out);
    }

    /// Whether [`Decoder::decode`] goes by arithmetic, not the table.
    pub fn by_arithmetic(&self) -> bool {
        self.ramp.is_some()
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

/// [`Threshold::membership`] of a 16-bit value in integer arithmetic, on
/// the value as an `i32` (the vectorisable form of the table):
///
/// - `254 m`, rounded, is `(A d + B) >> 20` for each end of the window,
///   `d` the value's distance inside that end (clamped to ±`d_max`, past
///   which `m` is 0 or 1 anyway): `A` = 254 / `ramp_width` and `B` the
///   ramp's offset at the end's integer neighbour, both in fixed point
///   with 20 fraction bits, with the ½ of the rounding and a bias of just
///   over `d_max / 2` units, more than `A`'s rounding error over `d`, so
///   that an exact half (which the table rounds up) is not pushed below it;
/// - the lower of the two, clamped to 0..=254, then `+ 1` and at least
///   [`HALF`] inside the window, at most `HALF − 1` outside it, as the
///   table does.
///
/// Fixed point rounds `A` and `B`: [`Ramp16::matches`] checks every
/// stored value against the table before a decoder uses it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Ramp16 {
    signed: bool,
    /// No upper end (`hi` past every value).
    one_sided: bool,
    /// Inside the window: `lo ≤ v ≤ hi` (integers; `hi` past every value
    /// for a one-sided threshold).
    lo: i32,
    hi: i32,
    a: i32,
    b_lo: i32,
    b_hi: i32,
    d_max: i32,
}

impl Ramp16 {
    fn new(dtype: Dtype, t: Threshold, ramp_width: f64) -> Option<Self> {
        let signed = match dtype {
            Dtype::I16 => true,
            Dtype::U16 => false,
            Dtype::U8 => return None,
        };
        // a ramp narrower than two units, or wide enough to overflow the
        // fixed point, is left to the table
        if !(2.0..=16384.0).contains(&ramp_width) {
            return None;
        }
        let fixed = |x: f64| (x * f64::from(1 << 20)).round();
        let lo = t.lo.ceil();
        // an upper end past every stored value and its ramp is no end
        let one_sided = !t.hi.is_finite() || t.hi > 65535.0 + ramp_width;
        let hi = if one_sided {
            f64::from(1 << 20)
        } else {
            t.hi.floor()
        };
        if !(-40000.0..=70000.0).contains(&lo) || hi < lo {
            return None;
        }
        let slope = 254.0 / ramp_width;
        let d_max = (ramp_width / 2.0).ceil() + 2.0;
        // 254 m at the end's integer neighbour, plus the rounding's ½ and
        // the bias
        // A's rounding is at most ½ unit, so at most d_max / 2 units over
        // the clamped distances: the bias just exceeds that, and no more
        // (a wider one rounds up values just below a half)
        let bias = (d_max / 2.0).ceil() + 1.0;
        let b_lo = fixed(127.0 + slope * (lo - t.lo) + 0.5) + bias;
        let b_hi = if !one_sided {
            fixed(127.0 + slope * (t.hi - hi) + 0.5) + bias
        } else {
            // no upper end: past 254 whatever the value
            fixed(300.0)
        };
        Some(Ramp16 {
            signed,
            one_sided,
            lo: lo as i32,
            hi: hi as i32,
            a: fixed(slope) as i32,
            b_lo: b_lo as i32,
            b_hi: b_hi as i32,
            d_max: d_max as i32,
        })
    }

    /// The membership of value `v`; `TWO_ENDS` false for a one-sided
    /// threshold (no upper end to compute).
    #[inline(always)]
    fn membership_of<const TWO_ENDS: bool>(self, v: i32) -> u8 {
        let d_lo = (v - self.lo).clamp(-self.d_max, self.d_max);
        let mut m = (self.a * d_lo + self.b_lo) >> 20;
        let mut inside = v >= self.lo;
        if TWO_ENDS {
            let d_hi = (self.hi - v).clamp(-self.d_max, self.d_max);
            m = m.min((self.a * d_hi + self.b_hi) >> 20);
            inside &= v <= self.hi;
        }
        let m = m.clamp(0, 254);
        // both, then a select (no branch: the loops vectorise)
        let (if_in, if_out) = ((m + 1).max(i32::from(HALF)), m.min(i32::from(HALF) - 1));
        (if inside { if_in } else { if_out }) as u8
    }

    /// Whether it gives `lut`'s value for every stored value, decoded by
    /// the path that serves (the one this CPU runs) over all 65,536 of
    /// them at once (the table is indexed by the raw bits).
    fn matches(&self, lut: &[u8]) -> bool {
        let bytes: Vec<u8> = (0..=u16::MAX).flat_map(u16::to_le_bytes).collect();
        let mut out = vec![0u8; 65536];
        self.decode(&bytes, &mut out);
        out == lut
    }

    fn decode(self, bytes: &[u8], out: &mut [u8]) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above), the only thing
            // `decode_avx2` requires beyond what `decode_portable` does.
            return unsafe { self.decode_avx2(bytes, out) };
        }
        self.decode_portable(bytes, out)
    }

    /// [`Ramp16::decode_portable`] compiled for AVX2: the same integer
    /// operations, so the same result.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn decode_avx2(self, bytes: &[u8], out: &mut [u8]) {
        self.decode_portable(bytes, out)
    }

    /// One loop per signedness and number of ends, whose body the
    /// compiler vectorises.
    #[inline(always)]
    fn decode_portable(self, bytes: &[u8], out: &mut [u8]) {
        match (self.signed, self.one_sided) {
            (true, true) => self.decode_as::<true, false>(bytes, out),
            (true, false) => self.decode_as::<true, true>(bytes, out),
            (false, true) => self.decode_as::<false, false>(bytes, out),
            (false, false) => self.decode_as::<false, true>(bytes, out),
        }
    }

    #[inline(always)]
    fn decode_as<const SIGNED: bool, const TWO_ENDS: bool>(self, bytes: &[u8], out: &mut [u8]) {
        for (o, c) in out.iter_mut().zip(bytes.chunks_exact(2)) {
            let v = if SIGNED {
                i32::from(i16::from_le_bytes([c[0], c[1]]))
            } else {
                i32::from(u16::from_le_bytes([c[0], c[1]]))
            };
            *o = self.membership_of::<TWO_ENDS>(v);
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

    /// The arithmetic decode gives each stored value's membership
    /// ([`membership`], the definition the table is made of) for all
    /// 65,536 bit patterns, and three more so that the length is no
    /// multiple of a vector, on the thresholds and ramps a study uses:
    /// one-sided, windows, fractional, signed and unsigned. It is checked
    /// as [`Ramp16::new`] makes it, before the decoder's own check against
    /// the table (which keeps a form that fails it from serving, and so
    /// would hide its errors here); the decoder is checked to serve by it.
    #[test]
    fn the_arithmetic_decode_gives_each_values_membership() {
        let mut bits: Vec<u16> = (0..=u16::MAX).collect();
        bits.extend([7, 165, 0x8000]);
        let bytes: Vec<u8> = bits.iter().flat_map(|v| v.to_le_bytes()).collect();
        let one = |lo| Some(Threshold::above(lo));
        let window = |lo, hi| Threshold::new(lo, hi).ok();
        // (…, whether the arithmetic serves: a ramp of 2 to 16,384 units)
        let cases = [
            (Dtype::I16, one(165.0), 200.0, true),
            (Dtype::I16, window(150.0, 900.0), 200.0, true),
            (Dtype::I16, window(150.0, 900.0), 50.0, true),
            (Dtype::I16, one(165.3), 37.5, true),
            (Dtype::I16, window(-200.5, -100.25), 13.0, true),
            (Dtype::I16, window(-32768.0, 32767.0), 400.0, true),
            (Dtype::I16, one(32000.0), 2000.0, true),
            // an upper end past every value (its i32 would overflow)
            (Dtype::I16, window(150.0, 3e9), 200.0, true),
            (Dtype::U16, window(150.0, 65600.0), 200.0, true),
            (Dtype::U16, one(1189.0), 200.0, true),
            (Dtype::U16, window(1174.0, 1924.0), 100.0, true),
            (Dtype::U16, window(0.0, 70000.0), 3.0, true),
            // ramps it leaves to the table
            (Dtype::I16, one(165.0), 1.0, false),
            (Dtype::I16, one(165.0), 20000.0, false),
        ];
        for (dtype, threshold, ramp, arithmetic) in cases {
            let t = threshold.expect("a threshold");
            let made = Ramp16::new(dtype, t, ramp);
            assert_eq!(made.is_some(), arithmetic, "{dtype:?} {t:?} ramp {ramp}");
            if let Some(r) = made {
                let mut out = vec![1u8; bits.len()];
                r.decode(&bytes, &mut out);
                for (k, &b) in bits.iter().enumerate() {
                    let v = match dtype {
                        Dtype::I16 => f64::from(b as i16),
                        _ => f64::from(b),
                    };
                    let want = membership(v, threshold, ramp);
                    assert_eq!(
                        out[k], want,
                        "{dtype:?} {t:?} ramp {ramp}: value {v} gave {} against {want}",
                        out[k]
                    );
                }
            }
            assert_eq!(
                Decoder::new(dtype, threshold, ramp).by_arithmetic(),
                arithmetic,
                "{dtype:?} {t:?} ramp {ramp}"
            );
        }
    }
}
