//! The paper's method, one file per step: GVF, snake, section, contour,
//! ring (intersection prevention, alignment), and the tracker that grows
//! the snake through the slice window.

pub mod choose;
pub mod contour;
pub mod gvf;
pub mod ring;
pub mod section;
pub mod sectioner;
pub mod snake;
pub mod track;
