//! The flow solver's layer (above `export`, whose OpenFOAM writer its
//! reference case uses; below `stream`): steady
//! incompressible flow through the lumen on the hex O-grid — the
//! finite-volume mesh, the flow extensions, the linear solvers, SIMPLE for
//! laminar flow, one flow problem and its read-outs, the 1-D estimate, and
//! the pictures of a flow study.

pub mod case;
pub mod developed;
pub mod discrete;
pub mod estimate;
pub mod extend;
pub mod foam_case;
pub mod fvmesh;
pub mod linear;
pub mod plots;
pub mod simple;
pub mod study;
pub mod turbulence;
