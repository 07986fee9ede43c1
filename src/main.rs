//! The `lumenmesh` command line.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use lumenmesh::Dtype;
use lumenmesh::phantom::{self, PhantomSpec, Preset};
use lumenmesh::pipeline::{self, Mode};
use lumenmesh::{Config, FlowModel};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

#[derive(Parser)]
#[command(
    name = "lumenmesh",
    version,
    about = "Structured quad meshes of tubular lumens (urethra) from CT slices"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum DtypeArg {
    U8,
    U16,
    I16,
}

#[derive(clap::Args)]
struct PhantomArgs {
    /// Slice width and height, pixels (default 96 × 96; the pelvis
    /// 256 × 208).
    #[arg(long)]
    width: Option<usize>,
    #[arg(long)]
    height: Option<usize>,
    /// Number of slices (default 90; the pelvis 100).
    #[arg(long)]
    slices: Option<usize>,
    /// Voxel spacing sx,sy,sz in mm.
    #[arg(long, default_value = "0.6,0.6,1.0", value_parser = parse_spacing)]
    spacing: [f64; 3],
    /// u8: binary mask; i16: CT in HU with contrast, noise and a bright
    /// structure (the pelvis: its bones and bladder); u16: the same CT
    /// values + 1024. Default u8; the pelvis i16.
    #[arg(long, value_enum)]
    dtype: Option<DtypeArg>,
    /// Lumen radius, mm.
    #[arg(long, default_value_t = 3.0)]
    radius_mm: f64,
    /// Minor/major axis ratio of the elliptic preset.
    #[arg(long, default_value_t = 0.45)]
    ellipse_ratio: f64,
    /// Random wall-position noise of the mask, mm (uniform ±).
    #[arg(long, default_value_t = 0.0)]
    boundary_noise_mm: f64,
    /// CT noise standard deviation, HU.
    #[arg(long, default_value_t = 20.0)]
    noise_hu: f64,
    /// Add a disconnected bright structure to a mask phantom.
    #[arg(long)]
    bright: bool,
    /// Collapse the lumen (radius 0) over this many mm midway, tapering over
    /// 3 mm either side: the lumen vanishes for a few slices.
    #[arg(long, default_value_t = 0.0)]
    collapse_mm: f64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// What `mesh` and `watch` share.
#[derive(Args)]
struct RunArgs {
    /// Output folder (created if needed).
    #[arg(long)]
    out: PathBuf,
    /// TOML config overriding config/default.toml's values.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Continue an interrupted run into the same OUT: keep the complete
    /// rings of OUT/rings.jsonl (a torn last line is dropped), go on with
    /// the slices already there and those still arriving, append only what
    /// follows.
    #[arg(long)]
    resume: bool,
    /// Formats to write beyond the default outputs, comma-separated:
    /// openfoam, plot3d, vtu (the hexahedral volume mesh), vts, vtp, ply,
    /// obj (the surface), csv (one row per ring), plot (area profile, SVG).
    #[arg(long, value_name = "LIST")]
    export: Option<String>,
    /// Lumen threshold of an intensity series (HU for DICOM), overriding
    /// the config's and the series': VALUE (lumen where value ≥ it) or
    /// LO:HI (lumen where LO ≤ value ≤ HI: a contrast window that leaves
    /// out bone cortex; `--threshold=-100:300` for a negative LO).
    #[arg(long, value_name = "VALUE|LO:HI")]
    threshold: Option<lumenmesh::Threshold>,
    /// Of a DICOM folder holding several series, the SeriesInstanceUID to
    /// mesh (default: the series with the most files).
    #[arg(long, value_name = "UID")]
    series_uid: Option<String>,
    /// A point on the urethra, mm, in the output frame (voxel frame for a
    /// raw series, patient LPS for DICOM, the sform frame for NIfTI): the
    /// structure passing within 5 mm of it is meshed, from its start to
    /// its end. `--seed=-12.5,30,4` for a negative first value.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_spacing_any, allow_hyphen_values = true)]
    seed: Option<[f64; 3]>,
    /// watch: serve the live figures while the run lasts on [HOST:]PORT
    /// (host 127.0.0.1 unless given): OpenMetrics text at /metrics
    /// (per-slice latency histogram, slices in, rings out, lag, discarded
    /// sections, sink busy time) and a live page at / (latency over the
    /// slices, the area profile). No authentication: keep it on the
    /// loopback address unless the network is trusted.
    #[arg(long, value_name = "[HOST:]PORT")]
    metrics: Option<String>,
    /// watch: an OpenIGTLink server on [HOST:]PORT (host 127.0.0.1 unless
    /// given; 18944 is the port 3D Slicer's OpenIGTLinkIF connects to):
    /// POLYDATA lumenmesh_surface and lumenmesh_centerline, STRING
    /// lumenmesh_status, at most viewer.max_hz times a second. No
    /// authentication: keep it on the loopback address unless the
    /// network is trusted.
    #[arg(long, value_name = "[HOST:]PORT")]
    igtl: Option<String>,
    /// After meshing, the flow through the mesh at these flow rates, ml/s,
    /// comma-separated (as `lumenmesh flow OUT --flow-ml-s LIST`).
    #[arg(long, value_name = "LIST", value_delimiter = ',')]
    flow_ml_s: Vec<f64>,
    /// The flow model of --flow-ml-s (as `lumenmesh flow --model`).
    #[arg(long, value_name = "MODEL")]
    model: Option<FlowModel>,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum FormatArg {
    Raw,
    Dicom,
    Nifti,
}

#[derive(Subcommand)]
enum Cmd {
    /// Mesh a complete study: a raw series folder (series.toml +
    /// slice_NNNNN.raw), a DICOM folder, or a NIfTI file (.nii, .nii.gz).
    Mesh {
        /// The series folder, DICOM folder or NIfTI file.
        series: PathBuf,
        #[command(flatten)]
        run: RunArgs,
    },
    /// Mesh a series folder while a scanner writes it: rings are appended to
    /// OUT/rings.jsonl as they become final; at the end (the promised slice
    /// count, an END file, or Ctrl-C) the same outputs as `mesh`. With
    /// --resume, continue a run that was killed (power loss, SIGKILL): the
    /// mesh ends as a run without the interruption would give.
    Watch {
        /// The folder the scanner writes (a raw series or DICOM files).
        series: PathBuf,
        #[command(flatten)]
        run: RunArgs,
    },
    /// Write an analytic phantom series folder plus truth.json.
    Phantom {
        #[arg(value_enum)]
        preset: Preset,
        /// Output folder (for --format nifti: the .nii or .nii.gz file's
        /// folder, the file being OUT/phantom.nii.gz).
        #[arg(long)]
        out: PathBuf,
        /// raw: series.toml + slice_NNNNN.raw; dicom: one .dcm per slice
        /// (CT, Explicit VR LE, RescaleIntercept −1024, shuffled file
        /// names, the origin below); nifti: OUT/phantom.nii.gz (i16 HU or
        /// a u8 mask, sform and qform: i → −x, j → −y, the origin below).
        #[arg(long, value_enum, default_value = "raw")]
        format: FormatArg,
        /// World position of voxel (0, 0, 0) for --format dicom and nifti, mm.
        #[arg(long, default_value = "-120.5,-95.25,310.0", value_parser = parse_spacing_any)]
        origin_mm: [f64; 3],
        #[command(flatten)]
        args: PhantomArgs,
    },
    /// Simulated scanner: write a series folder slice by slice at a steady
    /// pace (atomically: *.tmp then rename), from a phantom or a series.
    Simulate {
        /// Phantom preset to render (or use --from).
        #[arg(value_enum, required_unless_present = "from")]
        preset: Option<Preset>,
        /// Copy the slices of this series folder instead of a phantom.
        #[arg(long, conflicts_with = "preset")]
        from: Option<PathBuf>,
        /// Series folder to write.
        #[arg(long)]
        to: PathBuf,
        /// Slices per second.
        #[arg(long, default_value_t = 50.0)]
        rate: f64,
        /// Random offset (±) of each slice's write time, ms.
        #[arg(long, default_value_t = 0.0)]
        jitter_ms: f64,
        /// Number of slices (default: all of the source; for a phantom, the
        /// study's length). Rendering a 512 × 512 CT phantom takes ~10 ms a
        /// slice: for faster paces, write it once with `phantom` and use --from.
        #[arg(long)]
        count: Option<usize>,
        #[command(flatten)]
        args: PhantomArgs,
    },
    /// Flow through a finished mesh (the OUT of `mesh` or `watch`) at each
    /// flow rate: steady incompressible SIMPLE on the hex O-grid with flow
    /// extensions, laminar or k-ε. Writes OUT/flow/summary.json (pressure
    /// drop, Reynolds numbers, y+, convergence, the 1-D estimate),
    /// OUT/flow/q{Q}/profile.csv (pressure along the urethra, per ring),
    /// OUT/flow/q{Q}/fields.vtu, the OpenFOAM case OUT/flow/openfoam/q{Q},
    /// and pictures: OUT/flow/pressure_along.svg, OUT/flow/dp_vs_flow.svg
    /// and OUT/flow/q{Q}/sections.svg.
    Flow {
        /// A finished mesh output folder.
        out: PathBuf,
        /// Flow rates, ml/s, comma-separated (each run starts from the
        /// previous one's solution).
        #[arg(long, value_name = "LIST", value_delimiter = ',', required = true)]
        flow_ml_s: Vec<f64>,
        /// laminar, k-epsilon (standard k-ε with wall functions) or auto
        /// (k-ε where the Reynolds number at the inlet or the narrowest
        /// ring passes flow.transition_re); default: the config's
        /// flow.model (auto).
        #[arg(long, value_name = "MODEL")]
        model: Option<FlowModel>,
        /// TOML config overriding config/default.toml's values ([flow],
        /// [hex]). The smoothing σ that sets the closing caps' domes the
        /// domain leaves out is the mesh run's, from its report.json
        /// ([field] sigma_mm only where the folder has no report).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// The built-in example: a urethra-like phantom of the paper's size
    /// (286 × 286 × 151), meshed and checked against its truth.
    Demo {
        #[arg(long, default_value = "demo-out")]
        out: PathBuf,
        #[arg(long, value_enum, default_value = "urethra")]
        preset: Preset,
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

fn parse_spacing(s: &str) -> Result<[f64; 3], String> {
    match parse_spacing_any(s) {
        Ok(v) if v.iter().all(|x| *x > 0.0) => Ok(v),
        _ => Err("spacing must be three positive numbers sx,sy,sz (mm)".into()),
    }
}

/// Three finite numbers x,y,z (mm), any sign.
fn parse_spacing_any(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|e| format!("{x}: {e}")))
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [a, b, c] if [a, b, c].iter().all(|x| x.is_finite()) => Ok([*a, *b, *c]),
        _ => Err("give three finite numbers x,y,z (mm)".into()),
    }
}

fn load_config(path: Option<&Path>) -> lumenmesh::Result<Config> {
    match path {
        Some(p) => Config::from_file(p),
        None => Ok(Config::default()),
    }
}

fn spec_from(preset: Preset, a: &PhantomArgs) -> PhantomSpec {
    let mut s = PhantomSpec::new(preset);
    s.width = a.width.unwrap_or(s.width);
    s.height = a.height.unwrap_or(s.height);
    s.slices = a.slices.unwrap_or(s.slices);
    s.spacing_mm = a.spacing;
    s.dtype = match a.dtype {
        None => s.dtype,
        Some(DtypeArg::U8) => Dtype::U8,
        Some(DtypeArg::U16) => Dtype::U16,
        Some(DtypeArg::I16) => Dtype::I16,
    };
    s.radius_mm = a.radius_mm;
    s.ellipse_ratio = a.ellipse_ratio;
    s.boundary_noise_mm = a.boundary_noise_mm;
    s.noise_hu = a.noise_hu;
    s.bright_structure = a.bright;
    s.collapse_mm = a.collapse_mm;
    s.seed = a.seed;
    s
}

fn write_phantom(spec: &PhantomSpec, dir: &Path) -> lumenmesh::Result<phantom::TubeTruth> {
    let n = spec.slices;
    phantom::write_series(spec, dir, &mut |k| {
        if (k + 1) % 25 == 0 || k + 1 == n {
            eprintln!("phantom: {}/{} slices", k + 1, n);
        }
    })
}

fn stop_flag() -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(sig, Arc::clone(&stop)) {
            eprintln!("lumenmesh: warning: cannot catch signal {sig}: {e}");
        }
    }
    stop
}

/// Runs the pipeline; `keep` keeps every ring in memory for the caller
/// (the demo's accuracy check), otherwise they live only in the ring log.
fn mesh(
    series: &Path,
    run: &RunArgs,
    mode: Mode,
    keep: bool,
) -> lumenmesh::Result<pipeline::RunOutcome> {
    let mut cfg = load_config(run.config.as_deref())?;
    if let Some(t) = run.threshold {
        cfg.input.threshold = Some(t);
    }
    if let Some(s) = run.seed {
        cfg.input.seed = Some(s);
    }
    if let Some(uid) = &run.series_uid {
        cfg.input.series_uid = Some(uid.clone());
    }
    let exports = match &run.export {
        Some(list) => lumenmesh::parse_list(list)?,
        None => Vec::new(),
    };
    let out = run.out.as_path();
    if mode == Mode::Batch {
        eprintln!("lumenmesh: meshing {}", series.display());
    } else {
        eprintln!(
            "lumenmesh: watching {} (Ctrl-C ends the acquisition)",
            series.display()
        );
    }
    let opts = pipeline::RunOptions {
        mode,
        stop: stop_flag(),
        // the status line: progress of long batch runs, the live view
        status: true,
        keep_result: keep,
        resume: run.resume,
        exports,
        metrics: run.metrics.clone(),
        igtl: run.igtl.clone(),
    };
    if mode == Mode::Batch && opts.metrics.is_some() {
        return Err(lumenmesh::Error::Config(
            "--metrics serves a live run's figures: use it with watch".into(),
        ));
    }
    if mode == Mode::Batch && opts.igtl.is_some() {
        return Err(lumenmesh::Error::Config(
            "--igtl serves the growing mesh of a live run: use it with watch".into(),
        ));
    }
    let o = pipeline::run(series, out, &cfg, &opts)?;
    let r = &o.report;
    eprintln!(
        "lumenmesh: {} slices, {} rings ({} discarded), {} vertices, {:.0} ms, latency p50 {:.1} / p99 {:.1} / max {:.1} ms, lag {} slices (start-up {}, after it {}) → {}",
        r.slices,
        r.rings.count,
        r.discarded.len(),
        r.rings.count * r.nodes_per_ring,
        r.total_ms,
        r.latency_ms.p50,
        r.latency_ms.p99,
        r.latency_ms.max,
        r.lag_slices,
        r.start_lag_slices,
        r.steady_lag_slices,
        out.display()
    );
    if let Some(m) = &r.minimum_area {
        eprintln!(
            "lumenmesh: minimum area {:.2} mm² (equivalent diameter {:.2} mm) at ring {}, {:.1} mm along the centerline",
            m.area_mm2, m.equivalent_diameter_mm, m.ring, m.arc_length_mm
        );
    }
    if let Some(e) = o.intake_error {
        return Err(e);
    }
    if !run.flow_ml_s.is_empty() {
        flow_cmd(out, &run.flow_ml_s, run.model, cfg)?;
    }
    Ok(o)
}

fn run(cli: Cli) -> lumenmesh::Result<()> {
    match cli.cmd {
        Cmd::Mesh { series, run } => mesh(&series, &run, Mode::Batch, false).map(|_| ()),
        Cmd::Watch { series, run } => mesh(&series, &run, Mode::Live, false).map(|_| ()),
        Cmd::Phantom {
            preset,
            out,
            format,
            origin_mm,
            args,
        } => phantom_cmd(preset, &out, format, origin_mm, &args),
        Cmd::Simulate {
            preset,
            from,
            to,
            rate,
            jitter_ms,
            count,
            args,
        } => simulate_cmd(
            preset,
            from.as_deref(),
            &to,
            (rate, jitter_ms),
            count,
            &args,
        ),
        Cmd::Demo {
            out,
            preset,
            config,
        } => demo_cmd(&out, preset, config),
        Cmd::Flow {
            out,
            flow_ml_s,
            model,
            config,
        } => load_config(config.as_deref()).and_then(|cfg| flow_cmd(&out, &flow_ml_s, model, cfg)),
    }
}

/// `lumenmesh phantom`: a phantom in one of the three formats, and its truth.
fn phantom_cmd(
    preset: Preset,
    out: &Path,
    format: FormatArg,
    origin_mm: [f64; 3],
    args: &PhantomArgs,
) -> lumenmesh::Result<()> {
    let spec = spec_from(preset, args);
    match format {
        FormatArg::Raw => {
            write_phantom(&spec, out)?;
            eprintln!(
                "phantom: wrote {} (series.toml, slices, truth.json)",
                out.display()
            );
        }
        FormatArg::Dicom => {
            if spec.dtype == Dtype::U8 {
                return Err(lumenmesh::Error::Config(
                    "--format dicom writes CT: give --dtype i16 or u16".into(),
                ));
            }
            let truth = phantom::TubeTruth::new(&spec);
            lumenmesh::phantom::dicom::write_phantom(&spec, &truth, out, origin_mm)?;
            let frame = lumenmesh::phantom::dicom::phantom_frame(origin_mm);
            phantom::write_truth(&spec, &truth, out, &frame)?;
            eprintln!(
                "phantom: wrote {} ({} .dcm files, truth.json)",
                out.display(),
                spec.slices
            );
        }
        FormatArg::Nifti => {
            std::fs::create_dir_all(out).map_err(|e| lumenmesh::Error::io(out, e))?;
            let truth = phantom::TubeTruth::new(&spec);
            let file = out.join("phantom.nii.gz");
            lumenmesh::phantom::nifti::write_phantom(&spec, &truth, &file, origin_mm)?;
            let frame = lumenmesh::phantom::nifti::phantom_frame(origin_mm);
            phantom::write_truth(&spec, &truth, out, &frame)?;
            eprintln!("phantom: wrote {} and truth.json", file.display());
        }
    }
    Ok(())
}

/// `lumenmesh simulate`: a scanner writing a series at a pace; `pace` is
/// (slices per second, jitter in ms).
fn simulate_cmd(
    preset: Option<Preset>,
    from: Option<&Path>,
    to: &Path,
    (rate, jitter_ms): (f64, f64),
    count: Option<usize>,
    args: &PhantomArgs,
) -> lumenmesh::Result<()> {
    let source = match (preset, from) {
        (_, Some(dir)) => lumenmesh::phantom::simulate::Source::Series(Box::new(
            lumenmesh::SeriesInfo::open(dir, &Config::default().input)?,
        )),
        (Some(p), None) => {
            let mut spec = spec_from(p, args);
            // For a phantom, --count is the length of the study.
            if let Some(n) = count {
                spec.slices = n;
            }
            lumenmesh::phantom::simulate::Source::Phantom(spec)
        }
        (None, None) => {
            return Err(lumenmesh::Error::Config(
                "give a phantom preset or --from SERIES_DIR".into(),
            ));
        }
    };
    let pace = lumenmesh::phantom::simulate::Pace {
        slices_per_s: rate,
        jitter_ms,
        count,
        seed: args.seed,
    };
    let w = lumenmesh::phantom::simulate::run(&source, to, pace, &mut |k| {
        if (k + 1) % 50 == 0 {
            eprintln!("simulate: {} slices written", k + 1);
        }
    })?;
    eprintln!(
        "simulate: {} slices in {:.0} ms ({:.1} slices/s), at most {:.1} ms behind schedule → {}",
        w.slices,
        w.elapsed_ms,
        w.slices as f64 / (w.elapsed_ms / 1e3).max(1e-9),
        w.max_behind_ms,
        to.display()
    );
    Ok(())
}

/// `lumenmesh flow`: the solve at each flow rate, with a progress line,
/// the model of each, and a word where a laminar run's flow is likely
/// turbulent.
fn flow_cmd(
    out: &Path,
    flows_ml_s: &[f64],
    model: Option<FlowModel>,
    mut cfg: Config,
) -> lumenmesh::Result<()> {
    if let Some(m) = model {
        cfg.flow.model = m;
    }
    eprintln!(
        "lumenmesh: flow through {} at {flows_ml_s:?} ml/s (model {})",
        out.display(),
        match cfg.flow.model {
            FlowModel::Laminar => "laminar",
            FlowModel::KEpsilon => "k-epsilon",
            FlowModel::Auto => "auto: k-epsilon above flow.transition_re",
        }
    );
    let mut progress = |p: &lumenmesh::FlowProgress| {
        if p.iteration.is_multiple_of(20) {
            eprint!(
                "\rlumenmesh: flow {} ml/s: iteration {:5}, residuals mass {:.2e} momentum {:.2e}, Δp {:.2} Pa ",
                p.flow_ml_s, p.iteration, p.mass_residual, p.momentum_residual, p.dp_pa
            );
        }
    };
    let summary = lumenmesh::run_flow(out, flows_ml_s, &cfg, &mut progress)?;
    eprintln!();
    for r in &summary.runs {
        eprintln!(
            "lumenmesh: {} ml/s ({}): Δp {:.1} Pa over the urethra ({:.1} Pa with the extensions; 1-D estimate {:.1} Pa), Re {:.0} at the inlet, {:.0} at the narrowest ring{}, {} after {} iterations, {:.1} s",
            r.flow_ml_s,
            r.model,
            r.dp_pa,
            r.dp_patches_pa,
            r.estimate_dp_pa,
            r.reynolds_inlet,
            r.reynolds_narrowest,
            r.y_plus_mean
                .zip(r.y_plus_max)
                .map(|(m, x)| format!(", wall y+ {m:.1} mean, {x:.1} max"))
                .unwrap_or_default(),
            if r.converged {
                "converged"
            } else {
                "NOT CONVERGED"
            },
            r.iterations,
            r.wall_s
        );
        if r.model == "laminar" && r.reynolds_narrowest > cfg.flow.transition_re {
            eprintln!(
                "lumenmesh: {} ml/s: Reynolds {:.0} passes flow.transition_re ({:.0}): the flow is likely turbulent there, and a laminar solution underestimates its loss",
                r.flow_ml_s, r.reynolds_narrowest, cfg.flow.transition_re
            );
        }
    }
    eprintln!("lumenmesh: wrote {}", out.join("flow").display());
    Ok(())
}

/// `lumenmesh demo`: the urethra phantom at the paper's size, meshed and
/// checked against its truth.
fn demo_cmd(out: &Path, preset: Preset, config: Option<PathBuf>) -> lumenmesh::Result<()> {
    let mut spec = PhantomSpec::new(preset);
    spec.width = 286;
    spec.height = 286;
    spec.slices = 151;
    let series = out.join("series");
    let truth = write_phantom(&spec, &series)?;
    let run = RunArgs {
        out: out.join("mesh"),
        config,
        resume: false,
        export: None,
        threshold: None,
        series_uid: None,
        seed: None,
        metrics: None,
        igtl: None,
        flow_ml_s: Vec::new(),
        model: None,
    };
    let o = mesh(&series, &run, Mode::Batch, true)?;
    let acc = lumenmesh::phantom::evaluate::evaluate(&o.result, &truth);
    let text = serde_json::to_string_pretty(&acc).unwrap_or_default();
    println!("accuracy against the phantom's analytic truth:\n{text}");
    Ok(())
}

/// `LUMENMESH_LOG=debug` (or info, trace …) prints the pipeline's tracing
/// spans on stderr as they close, with their busy and idle times: one span
/// per stage call (smoothing and tracking per slice, writing per ring).
fn init_tracing() {
    let Ok(level) = std::env::var("LUMENMESH_LOG") else {
        return;
    };
    let level = match level.to_ascii_lowercase().as_str() {
        "error" => tracing::Level::ERROR,
        "warn" => tracing::Level::WARN,
        "info" => tracing::Level::INFO,
        "trace" => tracing::Level::TRACE,
        _ => tracing::Level::DEBUG,
    };
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_max_level(level)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_span_events(tracing_subscriber::fmt::format::FmtSpan::CLOSE)
        .init();
}

fn main() -> ExitCode {
    init_tracing();
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("lumenmesh: error: {e}");
            ExitCode::FAILURE
        }
    }
}
