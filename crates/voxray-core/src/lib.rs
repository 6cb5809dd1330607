//! voxray-core: the rendering engine of voxray, in pure Rust.
//!
//! A [`Volume`] is a borrowed grid of voxels ([`Grid`]) placed in world space by a
//! [`Geometry`]; a [`Camera`] says how it is seen; [`render()`] casts one ray per pixel and
//! returns an [`Image`] of float values. Renders are pure functions of their inputs: the same
//! inputs give bit-identical images whatever the thread count.
//!
//! ```
//! use voxray_core::{render, AnyVolume, Camera, Geometry, Grid, Mode, RenderSettings, Volume};
//!
//! let data = vec![1.0f32; 8 * 8 * 8];
//! let grid = Grid::new(&data, [8, 8, 8]).unwrap();
//! let volume = AnyVolume::F32(Volume::new(grid, Geometry::default()));
//! let settings = RenderSettings { mode: Mode::Xray, ..Default::default() };
//! let image = render(&volume, &Camera::orbit(0.0, 0.0, 16, 16), &settings).unwrap();
//! // Straight through a unit-density cube of side 8: the line integral is 8 everywhere.
//! assert!((image.values[8 * 16 + 8] - 8.0).abs() < 1e-5);
//! ```

#![warn(missing_docs)]
// Per-axis loops over `0..3` index several arrays at once; iterators would read worse.
#![allow(clippy::needless_range_loop)]
// Without the vector kernels (`--no-default-features`, or a non-x86_64 target) the flags and
// tables that only feed them go unread; the portable build must still compile cleanly.
#![cfg_attr(
    not(all(target_arch = "x86_64", feature = "simd")),
    allow(dead_code, unused_imports, unused_variables)
)]

pub mod camera;
pub mod cancel;
pub mod clip;
pub mod contour;
pub mod cpu;
pub mod error;
pub mod exec;
pub mod mesh;
pub mod minmax;
pub mod prepared;
pub mod ray;
pub mod render;
pub mod resample;
pub mod sampling;
pub mod slice;
pub mod threads;
pub mod volume;

pub use camera::{Camera, Orientation, Projection, ResolvedCamera};
pub use cancel::Cancel;
pub use clip::{ClipPlane, Clipping, MAX_CLIP_PLANES};
pub use contour::{contours, Polyline};
pub use error::{Error, Result};
pub use exec::{Exec, Kernels, Traversal};
pub use mesh::{
    isosurface, isosurface_brick, isosurface_slab_times, merge_at_voxels, render_mesh, IsoSettings,
    Mesh, MeshImage, MeshStats, Shading, DEFAULT_MAX_TRIANGLES,
};
pub use prepared::{BlockLevels, Prepared};
pub use render::composite::{draw_box, front_to_back, over, render_with_mesh, BoxStyle};
pub use render::layers::{
    colour_layer_maxima, render_layers, render_layers_brick, Blend, Layer, LayerBlock, LayerBrick,
    LayerSettings, LAYER_GHOST, MAX_LAYERS,
};
pub use render::lighting::Lighting;
pub use render::plan::{choices, Choices};
pub use render::transfer::{Curve, PreIntegrated, Region2D, TransferFunction, TransferFunction2D};
pub use render::{
    render, render_brick, render_cancellable, render_rgba, render_rgba_brick,
    render_rgba_cancellable, render_rgba_until, Brick, Classify, Dvr, GlobalGrid, Image, Look,
    Mode, Partial, RenderSettings, RgbaImage, COLOR_GHOST, DEFAULT_MAX_SAMPLES,
};
pub use resample::{resample, Resampled};
pub use sampling::Interpolation;
pub use slice::{slice, Plane, Slab, SlabMode};
pub use volume::{AnyVolume, Geometry, Grid, Volume, Voxel};
