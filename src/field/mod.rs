//! The lumen field: volume sampling, the smoother and the slice window.

pub mod smoother;
pub mod volume;
pub mod window;
