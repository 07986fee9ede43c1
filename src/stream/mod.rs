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

/// Room to reserve for a per-slice series (arrivals, stage times, writer
/// times, emissions) when the series promises `slices`: each then takes
/// what it holds, not up to twice that as a growing `Vec` would. At most
/// 2^16 slices, whatever a series file says; a longer study's series grow
/// as it comes.
pub(crate) fn per_slice_capacity(slices: Option<usize>) -> usize {
    slices.unwrap_or(0).min(1 << 16)
}
