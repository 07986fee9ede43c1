//! Meshes made of the rings: the quad surface, and the hexahedral O-grid.

pub mod hex;
pub mod quad;
pub mod ringlog;
