//! lumenmesh: structured quad meshes of tubular lumens (the urethra first)
//! from CT slices, by the GVF-snake method.
//!
//! The source is in layers, lowest first (`ARCHITECTURE.md` has the table
//! and `tests/layers.rs` the rule): `core` ← `intake`, `field` ← `method` ←
//! `mesh` ← `export` ← `flow` ← `stream` ← `phantom`. The layers are private;
//! what the command line, the tests, the benches and the examples use is
//! re-exported here. `phantom` (the analytic test data, its writers, the
//! simulated scanner and the evaluation against truth) is public whole.

mod core;
mod export;
mod field;
mod flow;
mod intake;
mod mesh;
mod method;
pub mod phantom;
mod stream;

// Configuration, errors, frames and geometry.
pub use crate::core::config::{Config, FlowModel, HexConfig, InputConfig};
pub use crate::core::error::{Error, Result};
pub use crate::core::frame::WorldFrame;
pub use crate::core::geometry::{Plane, any_perpendicular, line_angle_deg};
pub use crate::core::membership::{FULL, HALF, Threshold};

// Intake and the lumen field.
pub use crate::field::smoother::Smoother;
pub use crate::field::volume::{Field3, LumenField, NotReady, gaussian_blur};
pub use crate::field::window::SliceWindow;
pub use crate::intake::decode::{Decoder, Dtype};
pub use crate::intake::series::{SeriesInfo, slice_name};

// The method's steps, each a module (benches and property tests call their
// functions), and the tracker that runs them.
pub use crate::method::choose::{CandidateInfo, Chooser, Standing};
pub use crate::method::sectioner::Sectioner;
pub use crate::method::track::{Output, Tracker};
pub use crate::method::{contour, gvf, ring, snake};

// Meshes and their exports.
pub use crate::export::{Export, parse_list, write_export};
pub use crate::mesh::hex;
pub use crate::mesh::quad::QuadMesh;
pub use crate::mesh::ringlog::{RingLine, RingSet, decode_line};

// The flow: the finite-volume mesh, the laminar solver, the read-outs.
pub use crate::flow::case::{
    developed_inlet, developed_turbulent_inlet, ring_areas_m2, ring_pressures, ring_total_pressures,
};
pub use crate::flow::estimate::colebrook_smooth;
pub use crate::flow::fvmesh::{Boundary, FvMesh};
pub use crate::flow::simple::{
    Convergence, FlowState, LaminarCase, Scheme, solve, solve_k_epsilon,
};
pub use crate::flow::study::{DpFit, FlowProgress, FlowRun, FlowSummary, run_flow};
pub use crate::flow::turbulence::{KEpsilon, Turbulence, TurbulentFields};

// The mesher and the pipeline.
pub use crate::stream::mesher::{MeshResult, Study, mesh_study};
pub use crate::stream::pipeline::{self, Mode, RunOptions, RunOutcome, run_batch};
pub use crate::stream::ringlog::OUTPUT_FILES;
