//! The ray-cast isosurface: the first sample at or above the level, the crossing refined by
//! bisection of the trilinear field, shaded with the normal from the field's gradient (central
//! differences, in world units). With skipping, a ray steps over blocks whose largest value is
//! below the level. Where the object is cut (a ray's first sample is already at or above the
//! level: it enters through a clip plane or the box inside the object) the hit is on the cut
//! face and shaded with its normal, as a solid cut open looks: the gradient there is the
//! field's, not the face's, and would shade the face like sandpaper.

use std::cell::Cell;

use crate::render::integrate::field::{normal, Field};
use crate::render::integrate::{ColorPixel, Integrator, Ray};
use crate::render::lighting::Lights;
use crate::render::span::{Setup, Span};
use crate::render::traversal::Blocks;
use crate::volume::Voxel;

/// The iso integrator.
pub(crate) struct Iso<'r, 's, 'a, T> {
    pub field: &'r Field<'s, 'a, T>,
    /// The skipping blocks (over the grid's own sampler), when skipping.
    pub blocks: Option<Blocks<'s, 'a, T>>,
    pub level: f32,
    pub color: [f32; 3],
    pub lights: Lights,
    /// The box and clip planes, for the normals of cut faces.
    pub setup: &'r Setup,
}

impl<T: Voxel> Integrator for Iso<'_, '_, '_, T> {
    type Pixel = ColorPixel;
    type Scratch = ();

    fn miss(&self) -> ColorPixel {
        ([0.0; 4], f32::NAN)
    }

    fn ray(&self, ray: &Ray, _: &mut ()) -> ColorPixel {
        match &ray.span {
            None => self.miss(),
            Some(span) => iso_ray(
                self.field,
                self.blocks.as_ref(),
                span,
                self.level,
                self.color,
                &self.lights,
                self.setup,
            ),
        }
    }
}

fn iso_ray<T: Voxel>(
    field: &Field<'_, '_, T>,
    blocks: Option<&Blocks<'_, '_, T>>,
    span: &Span,
    level: f32,
    color: [f32; 3],
    lights: &Lights,
    setup: &Setup,
) -> ([f32; 4], f32) {
    let first = |j: i64, end: i64| (j..end).find(|&j| field.value(span.pos(j)) >= level);
    let hit = match blocks {
        // Blocks whose largest value is below the level cannot hold the hit.
        Some(blocks) => {
            let found = Cell::new(None);
            blocks.walk(
                span,
                |b, _| b.range.1 >= level,
                |j, end| {
                    if found.get().is_none() {
                        found.set(first(j, end));
                    }
                },
                |_| found.get().is_none(),
            );
            found.get()
        }
        None => first(span.j0, span.j1),
    };
    let Some(j) = hit else {
        return ([0.0; 4], f32::NAN);
    };
    // Bisect between the sample before (below the level) and this one.
    let at = |t: f64| -> [f32; 3] {
        let f = (t - span.t0) / span.step;
        [0, 1, 2].map(|a| span.a[a] + (f as f32) * span.delta[a])
    };
    if j == 0 {
        // A cut face: the hit is where the ray enters, shaded by the face's normal.
        let f = (span.t_in - span.t0) / span.step;
        let entry = [0, 1, 2].map(|a| span.a[a] as f64 + f * span.delta[a] as f64);
        let n = setup.entry_normal(entry);
        let world = field.to_world * glam::Vec3::new(n[0] as f32, n[1] as f32, n[2] as f32);
        let c = lights.color(color, world.normalize_or_zero());
        return ([c[0], c[1], c[2], 1.0], span.t_in as f32);
    }
    let mut t_hit = span.t(j);
    // The sample before lies below the level (else it, or a brick in front, would have the
    // hit); it may belong to the brick in front, whose ghost voxels this brick holds.
    if j > 0 {
        let (mut lo, mut hi) = (span.t(j - 1), span.t(j));
        for _ in 0..12 {
            let mid = 0.5 * (lo + hi);
            if field.sampler.trilinear(at(mid)) >= level {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        t_hit = hi;
    }
    let c = lights.color(color, normal(field.gradient(at(t_hit))));
    ([c[0], c[1], c[2], 1.0], t_hit as f32)
}
