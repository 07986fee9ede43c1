//! Run configuration: every tunable parameter of the method, with its unit.
//!
//! The defaults live in code *and* in `config/default.toml`; a test keeps the
//! two equal. A config file may set any subset of keys; an unknown key or an
//! out-of-range value is an error before any work starts.

use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::core::error::{Error, Result};
use crate::core::membership::Threshold;

/// Ceiling of `input.max_slice_pixels` (65536 × 65536): intake allocates a
/// slice's membership before reading it, and a limit near `u64::MAX` let a
/// `series.toml` ask for an allocation that aborts the program.
pub const MAX_SLICE_PIXELS: u64 = 1 << 32;

/// The whole configuration of a run.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub input: InputConfig,
    pub field: FieldConfig,
    pub gvf: GvfConfig,
    pub snake: SnakeConfig,
    pub section: SectionConfig,
    pub contour: ContourConfig,
    pub ring: RingConfig,
    pub stream: StreamConfig,
    /// The hexahedral O-grid of `--export openfoam,plot3d,vtu`.
    pub hex: HexConfig,
    /// The fluid and the flow solver (steady incompressible flow on the
    /// O-grid), and the 1-D pressure-drop estimate of a live run.
    pub flow: FlowConfig,
    /// The live view (`watch --igtl`).
    pub viewer: ViewerConfig,
}

/// The live view's OpenIGTLink snapshots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViewerConfig {
    /// Snapshots of the mesh sent at most this many times a second (and
    /// once at the end), Hz.
    pub max_hz: f64,
}

impl Default for ViewerConfig {
    fn default() -> Self {
        ViewerConfig { max_hz: 5.0 }
    }
}

/// The streaming pipeline (both `mesh` and `watch` run it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StreamConfig {
    /// Smoothed slices kept in the window. A section that needs an older
    /// slice is discarded; memory is bounded by this, not by the study. A
    /// structure that starts towards an image corner is judged (tube or
    /// not) only while its first slice is in the window.
    pub window_slices: usize,
    /// Capacity of each bounded channel between stages, in messages. When
    /// full, the sender blocks (back-pressure): no slice is ever dropped.
    pub channel_capacity: usize,
    /// `watch`: give up when no new slice has appeared for this long, ms.
    pub slice_timeout_ms: u64,
    /// `watch`: how long to wait for the acquisition to start (the series
    /// description, or the first DICOM files, and the first slice), ms.
    pub start_timeout_ms: u64,
    /// `watch`: how often the folder is looked at for a new slice, ms.
    pub poll_ms: u64,
    /// Workers that make the contours of rings one slice made final
    /// together (a bend lying along the slices finalises many at once):
    /// 2 spreads such a burst over both cores (on Linux, the mesher's
    /// thread pinned to its core and the worker kept off it while it
    /// lasts), 1 makes them all on the
    /// mesher's thread. The rings are the same either way.
    pub ring_workers: usize,
}

impl Default for StreamConfig {
    fn default() -> Self {
        StreamConfig {
            window_slices: 64,
            channel_capacity: 16,
            slice_timeout_ms: 10_000,
            start_timeout_ms: 600_000,
            poll_ms: 1,
            ring_workers: 2,
        }
    }
}

/// Intake limits and interpretation of the slice values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputConfig {
    /// Largest accepted slice, in pixels (width × height); larger series are
    /// refused before anything is allocated. At most [`MAX_SLICE_PIXELS`].
    pub max_slice_pixels: u64,
    /// Lumen threshold for intensity series, overriding `series.toml`'s
    /// `threshold`: one number (lumen where value ≥ it) or a window
    /// `[LO, HI]` (lumen where LO ≤ value ≤ HI). `None`: use the series'.
    pub threshold: Option<Threshold>,
    /// Of a DICOM folder holding several series, the SeriesInstanceUID to
    /// mesh (`--series-uid`). `None`: the series with the most files.
    pub series_uid: Option<String>,
    /// Partial-volume ramp for intensity series, in the series' intensity
    /// units: lumen membership rises linearly from 0 at `threshold − w/2` to
    /// 1 at `threshold + w/2`, so that voxels on the wall keep their
    /// sub-voxel information. 0 = hard threshold. About twice the
    /// lumen–threshold contrast keeps all of it; the wall stays where the
    /// value crosses the threshold whatever the width. Unused for masks
    /// without a threshold.
    pub ramp_width: f64,
    /// Smallest lumen region of a slice, mm², that starts the tracking at
    /// the lumen's first appearance; smaller specks (noise) are ignored.
    pub min_start_area_mm2: f64,
    /// A point on the urethra, mm, in the output frame (the voxel frame for
    /// raw series, patient LPS for DICOM, the sform frame for NIfTI): the
    /// structure passing within 5 mm of it is meshed, from its start to its
    /// end, whatever the other rules say (`--seed X,Y,Z`). `None`: the
    /// rules of `method::choose` pick it.
    pub seed: Option<[f64; 3]>,
}

/// The smoothed lumen field from which the edge map and the contours come.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FieldConfig {
    /// Standard deviation of the Gaussian `G_σ` applied to the lumen mask, in
    /// mm (isotropic in physical space, so anisotropic in voxels). It makes the
    /// edge map of the GVF and the sub-voxel wall position of the contours;
    /// the contour corrects the inward bias (σ²κ/2) it causes.
    pub sigma_mm: f64,
    /// Extra margin of the GVF box, in mm, beyond what it always holds: the
    /// lumen's radius (× 1.2), the edge map's support (2σ) and one voxel.
    pub margin_mm: f64,
    /// Set by the run, never read from a file: the slices are intensities
    /// decoded through a threshold's ramp, so a wall voxel holds the lumen's
    /// share of its volume — the voxel itself blurs the wall, as a box of
    /// its size (variance h²/12 along each axis). The contour's smoothing
    /// correction then takes σ² + (h_x² + h_y²)/24 for σ²; a mask, sampled
    /// at the voxel centres, has no such blur.
    #[serde(skip)]
    pub partial_volume: bool,
}

/// Gradient vector flow (Xu & Prince).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GvfConfig {
    /// Regularisation weight μ of the GVF energy, in mm² per unit time.
    pub mu: f64,
    /// Explicit iterations for the first box of the region of interest.
    pub iterations: u32,
    /// Iterations for each later box, warm-started from the previous one
    /// where they overlap (the incremental update as the tracking moves).
    /// A voxel lies in the boxes of about ten consecutive nodes, so it has
    /// diffused for ten times this many; and the section centring, not the
    /// snake, puts the node at last. 8 gives the accuracy of 12 (the
    /// default before) on the sweep and robustness cases, at two thirds of
    /// the GVF's cost.
    pub warm_iterations: u32,
    /// Fraction (0, 1] of the explicit stability bound used as the time step.
    pub time_step_fraction: f64,
}

/// The GVF snake that moves to the centerline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SnakeConfig {
    /// Desired distance between snake nodes `l_des`, in mm; also the spacing
    /// of the rings. Each new node is placed l_des ahead along the tangent
    /// and moves only in its normal plane.
    pub spacing_mm: f64,
    /// Largest number of snake iterations.
    pub iterations: u32,
    /// The snake has converged when no node moves more than this, in mm.
    pub tolerance_mm: f64,
    /// Largest move of a node in one iteration, as a fraction of the finest
    /// voxel spacing.
    pub step_fraction: f64,
    /// Largest number of passes that move each new node to the centroid of its
    /// cross-section (sub-voxel centering beyond the paper); at least one is
    /// made, and a pass that moves the node by less than a section pixel is
    /// the last (a further one would only re-sample the same plane).
    pub refine_passes: u32,
    /// Half-width, in nodes, of the centred difference that gives tangents.
    pub tangent_half_width: usize,
    /// Where the lumen vanishes (a collapsed urethra, a few empty slices),
    /// how far ahead along the last direction to look for it again, in mm;
    /// the gap is reported and the mesh goes on after it. 0: the tracking
    /// ends at the first section without lumen.
    pub max_gap_mm: f64,
}

/// The orthogonal cross-section planes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SectionConfig {
    /// Pixel size of the plane grid, in mm; 0 = half the finest voxel
    /// spacing. Never coarser than the finest voxel spacing.
    pub pixel_mm: f64,
    /// Half-width of the plane grid, in mm: the largest lumen radius that can
    /// be sectioned. A section whose lumen reaches it is discarded.
    pub half_extent_mm: f64,
}

/// Contour extraction: region growing and alpha shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContourConfig {
    /// Alpha-shape radius α, in plane pixels (paper: 2.5).
    pub alpha_px: f64,
    /// Level of the smoothed lumen field taken as the wall (0..1).
    pub iso_level: f64,
    /// Correct the inward shift σ²κ/2 that the smoothing causes (for
    /// intensity series with the voxel's box blur in σ², see
    /// [`FieldConfig::partial_volume`]).
    pub curvature_correction: bool,
}

/// Rings: resampling and alignment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RingConfig {
    /// Nodes per ring N (paper: 100).
    pub nodes_per_ring: usize,
}

impl Default for InputConfig {
    fn default() -> Self {
        InputConfig {
            max_slice_pixels: 4096 * 4096,
            threshold: None,
            series_uid: None,
            ramp_width: 200.0,
            min_start_area_mm2: 3.0,
            seed: None,
        }
    }
}

impl Default for FieldConfig {
    fn default() -> Self {
        FieldConfig {
            sigma_mm: 0.5,
            partial_volume: false,
            margin_mm: 0.0,
        }
    }
}

impl Default for GvfConfig {
    fn default() -> Self {
        GvfConfig {
            mu: 0.2,
            iterations: 60,
            warm_iterations: 8,
            time_step_fraction: 0.9,
        }
    }
}

impl Default for SnakeConfig {
    fn default() -> Self {
        SnakeConfig {
            spacing_mm: 1.0,
            iterations: 200,
            tolerance_mm: 0.01,
            step_fraction: 0.5,
            refine_passes: 3,
            tangent_half_width: 2,
            max_gap_mm: 12.0,
        }
    }
}

impl Default for SectionConfig {
    fn default() -> Self {
        SectionConfig {
            pixel_mm: 0.0,
            half_extent_mm: 20.0,
        }
    }
}

impl Default for ContourConfig {
    fn default() -> Self {
        ContourConfig {
            alpha_px: 2.5,
            iso_level: 0.5,
            curvature_correction: true,
        }
    }
}

impl Default for RingConfig {
    fn default() -> Self {
        RingConfig {
            nodes_per_ring: 100,
        }
    }
}

/// How the O-grid is laid out. A `[hex]` section of the config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HexConfig {
    /// Cells across the four outer blocks, from the core block's edge to
    /// the wall.
    pub radial_layers: usize,
    /// Geometric growth of the radial cell height from the wall inward: the
    /// wall cell is the thinnest and each next one `wall_growth` times
    /// thicker (1 = uniform layers; > 1 clusters the layers at the wall).
    pub wall_growth: f64,
    /// Gauss–Seidel sweeps of the Laplace smoothing of each section
    /// (0 = transfinite interpolation only).
    pub smoothing_iterations: usize,
    /// Size of the core block: its corners lie `core_fraction · √2` of the
    /// way from the ring's centre to the wall, so that in a circle of
    /// radius R the core is a square of half-width `core_fraction · R`.
    pub core_fraction: f64,
}

impl Default for HexConfig {
    fn default() -> Self {
        HexConfig {
            radial_layers: 8,
            wall_growth: 1.15,
            smoothing_iterations: 30,
            core_fraction: 0.5,
        }
    }
}

impl HexConfig {
    /// Checks every value's range.
    pub fn validate(&self) -> Result<()> {
        let check = |ok: bool, msg: &str| {
            if ok {
                Ok(())
            } else {
                Err(Error::Config(msg.to_string()))
            }
        };
        check(
            (1..=200).contains(&self.radial_layers),
            "hex.radial_layers must be in 1..=200",
        )?;
        check(
            self.wall_growth.is_finite() && (1.0..=3.0).contains(&self.wall_growth),
            "hex.wall_growth must be in [1, 3] (1 = uniform layers)",
        )?;
        check(
            self.smoothing_iterations <= 100_000,
            "hex.smoothing_iterations must be at most 100000",
        )?;
        check(
            self.core_fraction.is_finite() && (0.1..=0.65).contains(&self.core_fraction),
            "hex.core_fraction must be in [0.1, 0.65]",
        )
    }
}

/// The convection scheme of the flow solver's momentum equations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FlowScheme {
    /// The paper's: central differences where the cell Péclet number is
    /// below 2, upwind above it (first order where convection dominates).
    Hybrid,
    /// Second-order upwind (linear extrapolation from the upwind side), less
    /// numerical diffusion than `hybrid` at the urethra's Reynolds numbers.
    LinearUpwind,
}

/// Which flow model `lumenmesh flow` solves with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FlowModel {
    /// Laminar at every flow rate.
    Laminar,
    /// The standard k-ε model with wall functions at every flow rate.
    KEpsilon,
    /// k-ε where the Reynolds number at the inlet or at the narrowest ring
    /// passes `flow.transition_re`, laminar below.
    Auto,
}

impl std::str::FromStr for FlowModel {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "laminar" => Ok(FlowModel::Laminar),
            "k-epsilon" => Ok(FlowModel::KEpsilon),
            "auto" => Ok(FlowModel::Auto),
            _ => Err(format!(
                "{s:?} is not a flow model (laminar, k-epsilon or auto)"
            )),
        }
    }
}

/// The fluid (urine at body temperature) and the flow solver. A `[flow]`
/// section of the config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlowConfig {
    /// Density of the fluid, kg/m³. Default 1015: urine of specific gravity
    /// 1.015, inside the normal adult range of about 1.005–1.030 (Simerville,
    /// Maxted & Pahira, "Urinalysis: a comprehensive review", Am Fam
    /// Physician 71(6):1153–62, 2005). Whether the gravity is read against
    /// water at 4 °C or at 37 °C changes the density by under 1 %, less than
    /// its spread between patients.
    pub density_kg_m3: f64,
    /// Dynamic viscosity of the fluid, Pa·s. Default 0.00084: the mean
    /// kinematic viscosity of urine at 37 °C, 0.8293 mm²/s (64 patients,
    /// Inman et al., "The impact of temperature and urinary constituents on
    /// urine viscosity and its relevance to bladder hyperthermia
    /// treatment", Int J Hyperthermia 29(3):206–10, 2013), times the
    /// default density (0.8293e-6 m²/s × 1015 kg/m³ ≈ 0.84 mPa·s).
    pub viscosity_pa_s: f64,
    /// Lengths of the straight flow extensions added at the inlet and the
    /// outlet, in equivalent diameters of the first and the last ring: the
    /// inlet's lets the profile develop before the lumen, the outlet's keeps
    /// the fixed-pressure boundary away from the recirculation behind a
    /// stricture.
    pub extension_diameters: [f64; 2],
    /// Nodes per ring of the flow mesh (the ring log's rings are resampled
    /// to it): with `hex.radial_layers` it sets the O-grid's cells across,
    /// `nodes_per_ring / 4 + 2 · radial_layers`. Default 32: within 2 % of
    /// the finest level of the refinement study (`hil/flow_refinement.sh`:
    /// urethra phantom, 1 ml/s, 24 cells across −1.5 % of 48 across) at a
    /// quarter of its cells.
    pub nodes_per_ring: usize,
    /// Reynolds number (at the narrowest section, hydraulic diameter 4A/P)
    /// above which `--model auto` solves with the k-ε turbulence model
    /// instead of laminar flow.
    pub transition_re: f64,
    /// The flow model: `"auto"` (the default: k-ε above `transition_re`),
    /// `"laminar"` or `"k-epsilon"`; `--model` overrides it.
    pub model: FlowModel,
    /// k-ε inlet: the turbulence intensity, the r.m.s. velocity fluctuation
    /// over the mean inlet speed (0.05: a developed pipe flow's core).
    pub turbulence_intensity: f64,
    /// k-ε inlet: the mixing length that sets ε, in hydraulic diameters of
    /// the first ring (0.07: developed pipe flow).
    pub mixing_length_diameters: f64,
    /// Under-relaxation of k and ε, (0, 1].
    pub relax_turbulence: f64,
    /// Convergence: the mass and momentum residuals, each normalised by the
    /// inlet's mass or momentum flux, all below this (1e-4: the paper's
    /// 0.01 %).
    pub tolerance: f64,
    /// Largest number of outer (pressure-correction) iterations.
    pub max_iterations: u32,
    /// Under-relaxation of the velocity, (0, 1]: the fraction of each
    /// iteration's new velocity that is taken.
    pub relax_velocity: f64,
    /// Under-relaxation of the pressure correction, (0, 1].
    pub relax_pressure: f64,
    /// Convection scheme: `"hybrid"` (the paper's, the default) or
    /// `"linear-upwind"` (on the urethra phantom it converges at Re 230 at
    /// the narrowing but not at Re 910, and neither does simpleFoam's
    /// linearUpwind on the same case; hybrid converges there).
    pub scheme: FlowScheme,
    /// Flow rate of the 1-D pressure-drop estimate a live run shows, ml/s
    /// (15 ml/s: about a normal peak voiding flow).
    pub reference_flow_ml_s: f64,
}

impl Default for FlowConfig {
    fn default() -> Self {
        FlowConfig {
            density_kg_m3: 1015.0,
            viscosity_pa_s: 0.00084,
            extension_diameters: [5.0, 10.0],
            nodes_per_ring: 32,
            transition_re: 2000.0,
            model: FlowModel::Auto,
            turbulence_intensity: 0.05,
            mixing_length_diameters: 0.07,
            relax_turbulence: 0.7,
            tolerance: 1e-4,
            max_iterations: 3000,
            relax_velocity: 0.7,
            relax_pressure: 0.3,
            scheme: FlowScheme::Hybrid,
            reference_flow_ml_s: 15.0,
        }
    }
}

impl FlowConfig {
    /// Checks every value's range; each message names its key.
    pub fn validate(&self) -> Result<()> {
        let within = |x: f64, lo: f64, hi: f64| x.is_finite() && x >= lo && x <= hi;
        let fraction = |x: f64| x.is_finite() && x > 0.0 && x <= 1.0;
        check(
            within(self.density_kg_m3, 500.0, 3000.0),
            "flow.density_kg_m3 must be in [500, 3000] kg/m³",
        )?;
        check(
            within(self.viscosity_pa_s, 1e-5, 1.0),
            "flow.viscosity_pa_s must be in [1e-5, 1] Pa·s",
        )?;
        check(
            self.extension_diameters
                .iter()
                .all(|&d| within(d, 0.0, 100.0)),
            "flow.extension_diameters must be two lengths in [0, 100] diameters (inlet, outlet)",
        )?;
        check(
            (8..=512).contains(&self.nodes_per_ring) && self.nodes_per_ring.is_multiple_of(4),
            "flow.nodes_per_ring must be a multiple of 4 in 8..=512",
        )?;
        check(
            finite_pos(self.transition_re),
            "flow.transition_re must be > 0",
        )?;
        check(
            finite_pos(self.tolerance) && self.tolerance <= 0.1,
            "flow.tolerance must be in (0, 0.1]",
        )?;
        check(
            (1..=1_000_000).contains(&self.max_iterations),
            "flow.max_iterations must be in 1..=1000000",
        )?;
        check(
            fraction(self.relax_velocity),
            "flow.relax_velocity must be in (0, 1]",
        )?;
        check(
            fraction(self.relax_pressure),
            "flow.relax_pressure must be in (0, 1]",
        )?;
        check(
            within(self.turbulence_intensity, 1e-4, 0.5),
            "flow.turbulence_intensity must be in [0.0001, 0.5]",
        )?;
        check(
            within(self.mixing_length_diameters, 1e-3, 1.0),
            "flow.mixing_length_diameters must be in [0.001, 1] diameters",
        )?;
        check(
            fraction(self.relax_turbulence),
            "flow.relax_turbulence must be in (0, 1]",
        )?;
        check(
            finite_pos(self.reference_flow_ml_s) && self.reference_flow_ml_s <= 1000.0,
            "flow.reference_flow_ml_s must be in (0, 1000] ml/s",
        )
    }
}

fn check(ok: bool, what: &str) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(Error::Config(what.to_string()))
    }
}

fn finite_pos(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

impl Config {
    /// Reads a TOML config file; keys it does not set keep their defaults.
    ///
    /// # Errors
    /// The file cannot be read, is not UTF-8 TOML, has an unknown key, or a
    /// value out of range (see [`Config::validate`]).
    pub fn from_file(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::from_toml(path, &bytes)
    }

    /// Parses and validates the bytes of a config file without touching the
    /// disk (`path` names it in errors). [`Config::from_file`] reads the
    /// file and calls this; fuzzers call it directly.
    ///
    /// # Errors
    /// As [`Config::from_file`], except I/O.
    pub fn from_toml(path: &Path, bytes: &[u8]) -> Result<Self> {
        let text =
            std::str::from_utf8(bytes).map_err(|_| Error::bad_file(path, "not UTF-8 text"))?;
        let cfg: Config = toml::from_str(text)
            .map_err(|e| Error::bad_file(path, format!("invalid config: {e}")))?;
        cfg.validate()
            .map_err(|e| Error::bad_file(path, e.to_string()))?;
        Ok(cfg)
    }

    /// Checks every value's range. Called before any thread starts.
    pub fn validate(&self) -> Result<()> {
        check(
            (1..=MAX_SLICE_PIXELS).contains(&self.input.max_slice_pixels),
            "input.max_slice_pixels must be in 1..=4294967296 (65536 × 65536)",
        )?;
        check(
            self.viewer.max_hz.is_finite()
                && self.viewer.max_hz > 0.0
                && self.viewer.max_hz <= 1000.0,
            "viewer.max_hz must be in (0, 1000] (snapshots a second)",
        )?;
        if let Some(s) = self.input.seed {
            check(
                s.iter().all(|v| v.is_finite()),
                "input.seed must be three finite numbers [x, y, z] (mm)",
            )?;
        }
        if let Some(t) = self.input.threshold {
            check(
                Threshold::new(t.lo, t.hi).is_ok(),
                "input.threshold must be a number or a window [LO, HI] with LO < HI",
            )?;
        }
        check(
            self.input.ramp_width.is_finite() && self.input.ramp_width >= 0.0,
            "input.ramp_width must be ≥ 0 (0 = hard threshold)",
        )?;
        check(
            self.input.min_start_area_mm2.is_finite() && self.input.min_start_area_mm2 > 0.0,
            "input.min_start_area_mm2 must be > 0",
        )?;
        check(
            self.field.sigma_mm.is_finite()
                && self.field.sigma_mm >= 0.0
                && self.field.sigma_mm <= 5.0,
            "field.sigma_mm must be in [0, 5] mm",
        )?;
        check(
            self.field.margin_mm.is_finite() && self.field.margin_mm >= 0.0,
            "field.margin_mm must be ≥ 0",
        )?;
        check(finite_pos(self.gvf.mu), "gvf.mu must be > 0")?;
        check(
            self.gvf.time_step_fraction > 0.0 && self.gvf.time_step_fraction <= 1.0,
            "gvf.time_step_fraction must be in (0, 1]",
        )?;
        check(
            finite_pos(self.snake.spacing_mm),
            "snake.spacing_mm must be > 0",
        )?;
        check(
            finite_pos(self.snake.tolerance_mm),
            "snake.tolerance_mm must be > 0",
        )?;
        check(
            self.snake.step_fraction > 0.0 && self.snake.step_fraction <= 1.0,
            "snake.step_fraction must be in (0, 1]",
        )?;
        check(
            (1..=20).contains(&self.snake.tangent_half_width),
            "snake.tangent_half_width must be in 1..=20",
        )?;
        check(
            self.snake.max_gap_mm.is_finite() && (0.0..=200.0).contains(&self.snake.max_gap_mm),
            "snake.max_gap_mm must be in [0, 200]",
        )?;
        check(
            self.section.pixel_mm.is_finite() && self.section.pixel_mm >= 0.0,
            "section.pixel_mm must be ≥ 0 (0 = automatic)",
        )?;
        check(
            finite_pos(self.section.half_extent_mm) && self.section.half_extent_mm <= 200.0,
            "section.half_extent_mm must be in (0, 200] mm",
        )?;
        check(
            self.contour.alpha_px.is_finite() && self.contour.alpha_px >= 1.0,
            "contour.alpha_px must be ≥ 1 pixel",
        )?;
        check(
            self.contour.iso_level > 0.0 && self.contour.iso_level < 1.0,
            "contour.iso_level must be in (0, 1)",
        )?;
        check(
            (8..=10_000).contains(&self.ring.nodes_per_ring),
            "ring.nodes_per_ring must be in 8..=10000",
        )?;
        check(
            (8..=100_000).contains(&self.stream.window_slices),
            "stream.window_slices must be in 8..=100000",
        )?;
        check(
            (1..=4096).contains(&self.stream.channel_capacity),
            "stream.channel_capacity must be in 1..=4096",
        )?;
        check(
            (1..=2).contains(&self.stream.ring_workers),
            "stream.ring_workers must be 1 or 2",
        )?;
        check(
            self.stream.slice_timeout_ms > 0,
            "stream.slice_timeout_ms must be > 0",
        )?;
        check(
            self.stream.start_timeout_ms > 0,
            "stream.start_timeout_ms must be > 0",
        )?;
        check(
            (1..=1000).contains(&self.stream.poll_ms),
            "stream.poll_ms must be in 1..=1000",
        )?;
        self.hex.validate()?;
        self.flow.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_toml_equals_builtin_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/default.toml");
        let cfg = Config::from_file(&path).expect("config/default.toml parses");
        assert_eq!(cfg, Config::default());
    }

    #[test]
    fn unknown_keys_and_bad_values_are_errors() {
        let e = toml::from_str::<Config>("[ring]\nnodes = 100\n").unwrap_err();
        assert!(e.to_string().contains("unknown field"), "{e}");
        let bad = [
            "[contour]\nalpha_px = -1.0",
            "[ring]\nnodes_per_ring = 0",
            "[snake]\nspacing_mm = 0.0",
            "[field]\nsigma_mm = nan",
            "[gvf]\ntime_step_fraction = 1.5",
        ];
        for b in bad {
            let cfg: Config = toml::from_str(b).unwrap();
            assert!(cfg.validate().is_err(), "{b} should be refused");
        }
    }

    #[test]
    fn flow_values_out_of_range_are_refused_naming_the_key() {
        let bad = [
            ("density_kg_m3 = 100.0", "flow.density_kg_m3"),
            ("density_kg_m3 = inf", "flow.density_kg_m3"),
            ("viscosity_pa_s = 0.0", "flow.viscosity_pa_s"),
            ("viscosity_pa_s = nan", "flow.viscosity_pa_s"),
            (
                "extension_diameters = [5.0, -1.0]",
                "flow.extension_diameters",
            ),
            (
                "extension_diameters = [101.0, 10.0]",
                "flow.extension_diameters",
            ),
            ("transition_re = 0.0", "flow.transition_re"),
            ("tolerance = 0.0", "flow.tolerance"),
            ("tolerance = 0.5", "flow.tolerance"),
            ("max_iterations = 0", "flow.max_iterations"),
            ("relax_velocity = 0.0", "flow.relax_velocity"),
            ("relax_pressure = 1.5", "flow.relax_pressure"),
            ("reference_flow_ml_s = 0.0", "flow.reference_flow_ml_s"),
            ("reference_flow_ml_s = 2000.0", "flow.reference_flow_ml_s"),
        ];
        for (line, key) in bad {
            let cfg: Config = toml::from_str(&format!("[flow]\n{line}\n")).unwrap();
            let e = cfg.validate().expect_err(line).to_string();
            assert!(e.contains(key), "{line}: {e}");
        }
        // the bounds themselves are accepted
        let edge = "[flow]\nrelax_velocity = 1.0\nextension_diameters = [0.0, 100.0]\n";
        let cfg: Config = toml::from_str(edge).unwrap();
        cfg.validate().expect("bounds are inside the ranges");
    }

    #[test]
    fn flow_scheme_is_a_kebab_case_name() {
        let cfg: Config = toml::from_str("[flow]\nscheme = \"hybrid\"\n").unwrap();
        assert_eq!(cfg.flow.scheme, FlowScheme::Hybrid);
        let cfg: Config = toml::from_str("[flow]\nscheme = \"linear-upwind\"\n").unwrap();
        assert_eq!(cfg.flow.scheme, FlowScheme::LinearUpwind);
        for bad in ["\"upwind\"", "\"LinearUpwind\"", "1"] {
            let text = format!("[flow]\nscheme = {bad}\n");
            assert!(toml::from_str::<Config>(&text).is_err(), "{bad} accepted");
        }
        // two extension lengths, no more, no fewer
        assert!(toml::from_str::<Config>("[flow]\nextension_diameters = [5.0]\n").is_err());
    }
}
