//! What comes after the rays: the partial images of bricks and how they combine (sums, extremes,
//! the over operator in visibility order), and images laid over geometry (a mesh inside the
//! volume, the bounding box).

pub mod overlay;
pub mod partial;

pub use overlay::{draw_box, over, render_with_mesh, BoxStyle};
pub use partial::{front_to_back, Brick, GlobalGrid, Partial};
