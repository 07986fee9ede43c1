//! lumenmesh: structured quad meshes of tubular lumens (the urethra first)
//! from CT slices, by the GVF-snake method. See `ARCHITECTURE.md`.

pub mod cfd;
pub mod config;
pub mod contour;
pub mod dicom;
pub mod error;
pub mod evaluate;
pub mod export;
pub mod frame;
pub mod gvf;
pub mod hexmesh;
pub mod mesh;
pub mod mesher;
pub mod nifti;
pub mod phantom;
pub mod pipeline;
pub mod report;
pub mod ring;
pub mod section;
pub mod series;
pub mod simulate;
pub mod sink;
pub mod snake;
pub mod surface;
pub mod track;
pub mod volume;
pub mod window;

pub use config::Config;
pub use error::{Error, Result};
