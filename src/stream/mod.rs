//! The streaming pipeline: the mesher, the threads that run it, the ring
//! log and the report.

pub mod igtl;
pub mod intake;
pub mod mesher;
pub mod metrics;
pub mod pipeline;
pub mod report;
pub mod ringlog;
pub mod sink;
