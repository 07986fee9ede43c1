//! Lumen membership, the value every slice is decoded to: a byte per
//! voxel, 0 wholly outside the lumen, [`FULL`] wholly inside, partial
//! volume between (intensity series keep it through the threshold's ramp).
//! While the structure to mesh is being chosen, intensity series are also
//! decoded to levels against the window ([`Threshold::level`]): below,
//! across or above it, which membership alone cannot tell apart.

/// Membership of a voxel wholly inside the lumen.
pub const FULL: u8 = 255;
/// Membership from which a voxel counts as lumen.
pub const HALF: u8 = 128;

/// The lumen's intensity window: lumen where `lo ≤ value ≤ hi`. One number
/// (`threshold = 150`, `--threshold 150`) is the window `[150, ∞)`; a pair
/// (`threshold = [150, 900]`, `--threshold 150:900`) also cuts off what is
/// brighter than the lumen, such as bone cortex beside contrast.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "ThresholdToml", into = "ThresholdToml")]
pub struct Threshold {
    pub lo: f64,
    /// `f64::INFINITY` for a one-sided threshold.
    pub hi: f64,
}

/// How a threshold is written: one number or a pair.
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(untagged)]
enum ThresholdToml {
    One(f64),
    Pair([f64; 2]),
}

impl TryFrom<ThresholdToml> for Threshold {
    type Error = String;
    fn try_from(t: ThresholdToml) -> Result<Self, String> {
        match t {
            ThresholdToml::One(lo) => Threshold::new(lo, f64::INFINITY),
            ThresholdToml::Pair([lo, hi]) => Threshold::new(lo, hi),
        }
    }
}

impl From<Threshold> for ThresholdToml {
    fn from(t: Threshold) -> Self {
        if t.hi == f64::INFINITY {
            ThresholdToml::One(t.lo)
        } else {
            ThresholdToml::Pair([t.lo, t.hi])
        }
    }
}

impl Threshold {
    /// Lumen where `value ≥ lo`.
    pub fn above(lo: f64) -> Self {
        Threshold {
            lo,
            hi: f64::INFINITY,
        }
    }

    /// The window `[lo, hi]` (`hi` = ∞: one-sided).
    ///
    /// # Errors
    /// A bound is not a number, or the window is empty (`lo ≥ hi`).
    pub fn new(lo: f64, hi: f64) -> Result<Self, String> {
        if !lo.is_finite() || hi.is_nan() || hi == f64::NEG_INFINITY {
            return Err(format!("threshold bounds must be numbers (got {lo}, {hi})"));
        }
        if lo >= hi {
            return Err(format!(
                "threshold window {lo}:{hi} is empty: its low end must be below its high end"
            ));
        }
        Ok(Threshold { lo, hi })
    }

    /// Whether `value` lies in the window.
    pub fn contains(&self, value: f64) -> bool {
        value >= self.lo && value <= self.hi
    }

    /// The membership of `value` with a partial-volume ramp of
    /// `ramp_width` (intensity units) centred on each end of the window:
    /// at least [`HALF`] inside, below it outside, exactly [`HALF`] on an
    /// end; 0 = hard threshold.
    pub fn membership(&self, value: f64, ramp_width: f64) -> u8 {
        let inside = self.contains(value);
        if ramp_width > 0.0 {
            let m = (0.5 + (value - self.lo) / ramp_width)
                .min(0.5 + (self.hi - value) / ramp_width)
                .clamp(0.0, 1.0);
            if inside {
                ((m * 254.0).round() as u8 + 1).max(HALF)
            } else {
                ((m * 254.0).round() as u8).min(HALF - 1)
            }
        } else if inside {
            FULL
        } else {
            0
        }
    }
}

/// Level of a value below the window.
pub const LEVEL_BELOW: u8 = 0;
/// Level of a value above the window (brighter than the lumen: bone
/// cortex beside contrast).
pub const LEVEL_ABOVE: u8 = 255;
/// Above a one-sided threshold, levels span this many intensity units
/// (and clamp there): bone cortex and dense contrast in HU.
pub const ONE_SIDED_LEVEL_SPAN: f64 = 2000.0;

impl Threshold {
    /// The intensity units the levels `1..=254` span from `lo`.
    fn level_span(&self) -> f64 {
        if self.hi.is_finite() {
            self.hi - self.lo
        } else {
            ONE_SIDED_LEVEL_SPAN
        }
    }

    /// Where `value` lies against the window, in a byte: [`LEVEL_BELOW`],
    /// [`LEVEL_ABOVE`], or `1..=254` across the window from `lo` to `hi`
    /// (to `lo + ONE_SIDED_LEVEL_SPAN` for a one-sided threshold). What
    /// the candidates' mean intensity and their bright rims are read
    /// from; the membership alone cannot tell cortex from soft tissue.
    pub fn level(&self, value: f64) -> u8 {
        if value < self.lo {
            LEVEL_BELOW
        } else if value > self.hi {
            LEVEL_ABOVE
        } else {
            let t = ((value - self.lo) / self.level_span()).min(1.0);
            1 + (t * 253.0).round() as u8
        }
    }

    /// The intensity a level in `1..=254` stands for (the inverse of
    /// [`Threshold::level`] to within a level's width), fractional levels
    /// too (a mean of levels is the level of the mean intensity); `None`
    /// outside the window's levels.
    pub fn level_value(&self, level: f64) -> Option<f64> {
        (1.0..=254.0)
            .contains(&level)
            .then(|| self.lo + (level - 1.0) / 253.0 * self.level_span())
    }
}

impl std::str::FromStr for Threshold {
    type Err = String;
    /// `VALUE` or `LO:HI`.
    fn from_str(s: &str) -> Result<Self, String> {
        let number = |t: &str| {
            t.trim().parse::<f64>().map_err(|_| {
                format!("threshold {s:?}: {t:?} is not a number (give VALUE or LO:HI)")
            })
        };
        match s.split_once(':') {
            Some((lo, hi)) => Threshold::new(number(lo)?, number(hi)?),
            None => Threshold::new(number(s)?, f64::INFINITY),
        }
    }
}

impl std::fmt::Display for Threshold {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.hi == f64::INFINITY {
            write!(f, "{}", self.lo)
        } else {
            write!(f, "{}:{}", self.lo, self.hi)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_place_values_against_the_window_and_come_back() {
        let w = Threshold::new(165.0, 800.0).unwrap();
        assert_eq!(w.level(40.0), LEVEL_BELOW);
        assert_eq!(w.level(1300.0), LEVEL_ABOVE);
        assert_eq!(w.level(165.0), 1);
        assert_eq!(w.level(800.0), 254);
        let step = 635.0 / 253.0;
        for v in [165.0, 220.0, 400.0, 799.0] {
            let back = w.level_value(w.level(v) as f64).unwrap();
            assert!((back - v).abs() <= 0.5 * step + 1e-9, "{v} → {back}");
        }
        assert_eq!(w.level_value(LEVEL_ABOVE as f64), None);
        assert_eq!(w.level_value(LEVEL_BELOW as f64), None);
        // a mean of two levels is the mean of their intensities
        let (a, b) = (w.level_value(10.0).unwrap(), w.level_value(11.0).unwrap());
        assert!((w.level_value(10.5).unwrap() - 0.5 * (a + b)).abs() < 1e-9);
        let one = Threshold::above(150.0);
        assert_eq!(one.level(1e6), 254, "a one-sided threshold has no above");
        let back = one.level_value(one.level(1150.0) as f64).unwrap();
        assert!((back - 1150.0).abs() <= 0.5 * ONE_SIDED_LEVEL_SPAN / 253.0 + 1e-9);
    }

    #[test]
    fn thresholds_parse_from_a_number_or_a_window() {
        assert_eq!("150".parse::<Threshold>(), Ok(Threshold::above(150.0)));
        assert_eq!(
            "-100:300".parse::<Threshold>(),
            Threshold::new(-100.0, 300.0)
        );
        for bad in ["", "a", "300:100", "5:5", "1:x", "nan", "inf"] {
            assert!(bad.parse::<Threshold>().is_err(), "{bad:?}");
        }
        #[derive(serde::Deserialize)]
        struct T {
            threshold: Threshold,
        }
        let one: T = toml::from_str("threshold = 150").unwrap();
        assert_eq!(one.threshold, Threshold::above(150.0));
        let pair: T = toml::from_str("threshold = [150, 900.5]").unwrap();
        assert_eq!(pair.threshold, Threshold::new(150.0, 900.5).unwrap());
        let err = toml::from_str::<T>("threshold = [900, 150]").err().unwrap();
        assert!(err.to_string().contains("empty"), "{err}");
        assert!(toml::from_str::<T>("threshold = [1, 2, 3]").is_err());
    }

    #[test]
    fn a_window_ramps_at_both_ends() {
        let t = Threshold::new(100.0, 900.0).unwrap();
        for (v, want) in [
            (50.0, 0),
            (99.9, 0),
            (100.0, FULL),
            (500.0, FULL),
            (900.0, FULL),
            (901.0, 0),
        ] {
            assert_eq!(t.membership(v, 0.0), want, "{v}");
        }
        let w = 100.0;
        // exactly half on each end, rising inwards, zero a half-width out
        assert_eq!(t.membership(100.0, w), HALF);
        assert_eq!(t.membership(900.0, w), HALF);
        assert_eq!(t.membership(500.0, w), FULL);
        assert_eq!(t.membership(40.0, w), 0);
        assert_eq!(t.membership(960.0, w), 0);
        assert!(t.membership(75.0, w) < HALF && t.membership(75.0, w) > 0);
        assert!(t.membership(925.0, w) < HALF && t.membership(925.0, w) > 0);
        assert!(t.membership(125.0, w) > HALF && t.membership(125.0, w) < FULL);
        assert!(t.membership(875.0, w) > HALF && t.membership(875.0, w) < FULL);
        // symmetric about the window's middle
        for d in [5.0, 20.0, 45.0, 70.0] {
            assert_eq!(t.membership(100.0 + d, w), t.membership(900.0 - d, w));
            assert_eq!(t.membership(100.0 - d, w), t.membership(900.0 + d, w));
        }
        // one-sided: as a plain threshold
        let one = Threshold::above(100.0);
        assert_eq!(one.membership(1e9, w), FULL);
        assert_eq!(one.membership(100.0, w), HALF);
    }
}
