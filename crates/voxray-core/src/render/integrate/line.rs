//! X-ray and average: the line integral of the field along the ray, `sum f * weight`, where
//! every sample stands for `step` of ray except the first and the last, which reach to the box
//! faces (so a constant volume integrates exactly). Average divides by the chord length when
//! the partial images are finished ([`crate::render::composite::Partial::finish`]).
//!
//! With skipping, a ray steps over blocks whose values are all zero: adding zeros changes no
//! sum, so the picture is the same to the bit.

use crate::render::integrate::{Integrator, ProjectionPixel, Ray};
use crate::render::span::Span;
use crate::render::traversal::Blocks;
use crate::render::{Mode, Partial};
#[cfg(all(target_arch = "x86_64", feature = "simd"))]
use crate::sampling::avx2;
use crate::sampling::{Interpolation, Sampler};
use crate::volume::Voxel;

/// The line-integral integrator.
pub(crate) struct Line<'s, 'a, T> {
    pub sampler: &'s Sampler<'a, T>,
    pub interpolation: Interpolation,
    /// Samples go through the vector kernels in chunks of eight.
    pub vector: bool,
    /// The skipping blocks, when skipping.
    pub blocks: Option<Blocks<'s, 'a, T>>,
}

impl<T: Voxel> Line<'_, '_, T> {
    /// Sum of samples `[j, end)`.
    #[inline(always)]
    fn sum_range(&self, span: &Span, j: i64, end: i64) -> f64 {
        let mut sum = 0.0f64;
        match self.interpolation {
            #[cfg(all(target_arch = "x86_64", feature = "simd"))]
            Interpolation::Trilinear if self.vector => {
                let mut j = j;
                let mut v = [0f32; avx2::LANES];
                while j < end {
                    let m = (end - j).min(avx2::LANES as i64);
                    // SAFETY: `vector` holds only where the kernels run on this grid.
                    if unsafe {
                        self.sampler
                            .trilinear8(span.a, span.delta, j, end - 1, &mut v)
                    } {
                        // In sample order, as the scalar loop adds them.
                        for &x in v.iter().take(m as usize) {
                            sum += x as f64;
                        }
                    } else {
                        for k in j..j + m {
                            sum += self.sampler.trilinear(span.pos(k)) as f64;
                        }
                    }
                    j += m;
                }
            }
            Interpolation::Trilinear => {
                for j in j..end {
                    sum += self.sampler.trilinear(span.pos(j)) as f64;
                }
            }
            Interpolation::Nearest => {
                for j in j..end {
                    sum += self.sampler.nearest(span.pos(j)) as f64;
                }
            }
        }
        sum
    }

    /// `sum f * weight` over the samples the brick owns.
    fn line_integral(&self, span: &Span) -> f64 {
        let s = self.sampler;
        let sum = match &self.blocks {
            None => self.sum_range(span, span.j0, span.j1),
            Some(blocks) => {
                let mut sum = 0.0;
                // Adding the zeros of an all-zero block changes no sum.
                blocks.walk(
                    span,
                    |b, _| b.range != (0.0, 0.0),
                    |j, end| sum += self.sum_range(span, j, end),
                    |_| true,
                );
                sum
            }
        };
        let mut value = sum * span.step;
        // The end samples stand for the pieces of ray up to the box faces.
        let ends: &[i64] = if span.n == 1 { &[0] } else { &[0, span.n - 1] };
        for &j in ends {
            if (span.j0..span.j1).contains(&j) {
                let f = s.sample(span.pos(j), self.interpolation) as f64;
                value += (span.weight(j) - span.step) * f;
            }
        }
        value
    }
}

impl<T: Voxel> Integrator for Line<'_, '_, T> {
    type Pixel = ProjectionPixel;
    type Scratch = ();

    fn miss(&self) -> ProjectionPixel {
        (Partial::empty_value(Mode::Xray), f32::NAN, 0.0)
    }

    fn ray(&self, ray: &Ray, _: &mut ()) -> ProjectionPixel {
        match &ray.span {
            None => self.miss(),
            Some(span) => (self.line_integral(span), f32::NAN, ray.chord as f32),
        }
    }
}
