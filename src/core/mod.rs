//! The lowest layer: errors, the configuration, the world frame, geometry,
//! file writes, thread pinning. Imports nothing else of the crate.

pub mod affinity;
pub mod config;
pub mod error;
pub mod files;
pub mod frame;
pub mod geometry;
pub mod membership;
