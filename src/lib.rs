//! lumenmesh: structured quad meshes of tubular lumens (the urethra first)
//! from CT slices, by the GVF-snake method. See `ARCHITECTURE.md` for the
//! layers (lowest first) and the rule that keeps them apart.

pub mod core;
pub mod export;
pub mod field;
pub mod flow;
pub mod intake;
pub mod mesh;
pub mod method;
pub mod phantom;
pub mod stream;

pub use crate::core::config::Config;
pub use crate::core::error::{Error, Result};
