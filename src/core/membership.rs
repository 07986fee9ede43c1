//! Lumen membership, the one value every slice is decoded to: a byte per
//! voxel, 0 wholly outside the lumen, [`FULL`] wholly inside, partial
//! volume between (intensity series keep it through the threshold's ramp).

/// Membership of a voxel wholly inside the lumen.
pub const FULL: u8 = 255;
/// Membership from which a voxel counts as lumen.
pub const HALF: u8 = 128;
