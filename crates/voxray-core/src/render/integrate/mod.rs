//! Integration along one ray: one integrator per mode family, behind one trait.
//!
//! - [`mod@line`]: X-ray and average (the line integral of the field);
//! - [`extreme`]: MIP and MinIP (the extreme sample and where it first occurs);
//! - [`dvr`]: direct volume rendering (emission-absorption through a transfer function);
//! - [`iso`]: the ray-cast isosurface (the first crossing of a level, shaded);
//! - [`layers`]: several volumes read at the same ray positions (labels, channels, overlays).
//!
//! Each keeps its scalar and vector versions inside it. The tile driver
//! ([`crate::render::driver`]) hands every integrator the same [`Ray`], whatever the mode; the
//! integrator over several volumes sampled at one ray position ([`layers`]) is one more
//! implementation of [`Integrator`], with no change to the driver.

pub(crate) mod dvr;
pub(crate) mod extreme;
pub(crate) mod field;
pub(crate) mod iso;
pub(crate) mod layers;
pub(crate) mod line;

use crate::render::span::Span;
use crate::render::traversal::footprint::Footprints;

/// One pixel's ray, as the driver hands it to an integrator.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Ray {
    /// The samples the brick owns on this ray; `None` when the ray misses what is left of the
    /// volume (or, with first hits, meets no visible block).
    pub span: Option<Span>,
    /// The ray's chord through the global box and clip surfaces (0 when it misses).
    pub chord: f64,
    /// The pixel's column within its tile.
    pub col: usize,
    /// `span` starts at the ray's first sample in a visible block (the driver found it from
    /// the footprints; everything before it is transparent).
    pub entered: bool,
}

/// What a mode family computes along a ray.
pub(crate) trait Integrator: Sync {
    /// One pixel's result.
    type Pixel: Copy + Send + Sync;
    /// State kept from ray to ray within one tile, in the tile's row-major order (one per
    /// task, so it never makes a pixel depend on the thread count).
    type Scratch: Default + Send;

    /// The pixel of a ray that misses the volume.
    fn miss(&self) -> Self::Pixel;

    /// Called before the first ray of each tile.
    fn begin_tile(&self, _scratch: &mut Self::Scratch) {}

    /// The pixel of one ray.
    fn ray(&self, ray: &Ray, scratch: &mut Self::Scratch) -> Self::Pixel;

    /// The pixels of tile `t` at once, from the footprints (where the plan chose object order);
    /// `rays` row-major over the tile's `cols` columns, its corner pixel at `corner` (row,
    /// column); `out` holds one pixel per ray. By default, ray by ray.
    #[allow(clippy::too_many_arguments)]
    fn tile(
        &self,
        _footprints: &Footprints,
        _t: usize,
        _corner: (usize, usize),
        _cols: usize,
        rays: &[Ray],
        scratch: &mut Self::Scratch,
        out: &mut [Self::Pixel],
    ) {
        self.begin_tile(scratch);
        for (ray, px) in rays.iter().zip(out) {
            *px = self.ray(ray, scratch);
        }
    }
}

/// A projection pixel: the value (sum of `f * weight`, or the extreme), the ray parameter of
/// the extreme (NaN when none) and the chord length.
pub(crate) type ProjectionPixel = (f64, f32, f32);

/// A colour pixel: premultiplied RGBA and the depth (first surface, or where the opacity
/// passed one half; NaN where there is none).
pub(crate) type ColorPixel = ([f32; 4], f32);
