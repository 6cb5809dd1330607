//! Integration along one ray for the projection modes: X-ray, MIP, MinIP, average.
//!
//! With skipping on, a ray jumps over bricks of the min/max grid that cannot change its result:
//! all-zero bricks for X-ray and average (adding zero changes no sum), bricks whose maximum
//! cannot beat the running maximum for MIP (and the mirror for MinIP), and a MIP ray stops once
//! it has met the brick's largest value. Ties keep the first sample, so the skipped and the
//! plain picture are identical, depth included.

use crate::minmax::{MinMaxGrid, BRICK_SHIFT};
use crate::render::{Mode, RenderSettings};
use crate::sampling::{Interpolation, Sampler};
use crate::volume::Voxel;

/// The samples one brick owns on one ray: `j` in `[j0, j1)` of the ray's `n` global samples,
/// sample `j` at global index position `a + j * delta` and ray parameter `t0 + j * step`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Span {
    pub a: [f32; 3],
    pub delta: [f32; 3],
    pub j0: i64,
    pub j1: i64,
    pub n: i64,
    pub t0: f64,
    pub step: f64,
    pub t_in: f64,
    pub t_out: f64,
    /// Bound on the rounding error of sample positions, index units.
    pub margin: f32,
}

impl Span {
    #[inline(always)]
    fn pos(&self, j: i64) -> [f32; 3] {
        let j = j as f32;
        [
            self.a[0] + j * self.delta[0],
            self.a[1] + j * self.delta[1],
            self.a[2] + j * self.delta[2],
        ]
    }

    #[inline(always)]
    fn t(&self, j: i64) -> f64 {
        self.t0 + j as f64 * self.step
    }

    /// The length of ray that sample `j` stands for: `step`, except that the first and the last
    /// sample reach to the box faces, so the weights add up to the chord exactly.
    #[inline]
    fn weight(&self, j: i64) -> f64 {
        let t = self.t(j);
        let lo = if j == 0 {
            self.t_in
        } else {
            t - 0.5 * self.step
        };
        let hi = if j == self.n - 1 {
            self.t_out
        } else {
            t + 0.5 * self.step
        };
        hi - lo
    }
}

/// What stays fixed for every ray of a render.
pub(crate) struct Context<'s, 'a, T> {
    sampler: &'s Sampler<'a, T>,
    minmax: Option<&'s MinMaxGrid>,
    mode: Mode,
    interpolation: Interpolation,
    last_brick: [usize; 3],
    extreme: (f32, f32),
}

impl<'s, 'a, T: Voxel> Context<'s, 'a, T> {
    pub(crate) fn new(
        sampler: &'s Sampler<'a, T>,
        minmax: Option<&'s MinMaxGrid>,
        settings: &RenderSettings,
    ) -> Self {
        let extreme = minmax.map_or((f32::NEG_INFINITY, f32::INFINITY), |mm| {
            mm.ranges
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), r| {
                    (lo.min(r.0), hi.max(r.1))
                })
        });
        Context {
            sampler,
            minmax,
            mode: settings.mode,
            interpolation: settings.interpolation,
            last_brick: sampler.max_cell().map(|c| c >> BRICK_SHIFT),
            extreme,
        }
    }

    /// The ray's value (sum, or extreme) and the ray parameter of the extreme (NaN if none).
    #[inline]
    pub(crate) fn integrate(&self, span: &Span) -> (f64, f32) {
        match self.mode {
            Mode::Xray | Mode::Average => (self.line_integral(span), f32::NAN),
            Mode::Mip => self.extreme::<true>(span),
            Mode::Minip => self.extreme::<false>(span),
        }
    }

    /// The brick of sample `j` and the first sample after it that may lie outside that brick
    /// (always past `j`, at most `j1`).
    ///
    /// The exit is computed against the brick's faces pulled in by `span.margin`, a bound on
    /// the rounding of sample positions, so a sample counted as this brick's really lies in it.
    #[inline]
    fn brick_segment(&self, mm: &MinMaxGrid, span: &Span, j: i64) -> (usize, i64) {
        let c = self.sampler.cell(span.pos(j));
        let b = c.map(|c| c >> BRICK_SHIFT);
        let id = (b[2] * mm.bricks[1] + b[1]) * mm.bricks[0] + b[0];
        let offset = self.sampler.offset();
        let mut exit = f32::INFINITY;
        for a in 0..3 {
            let d = span.delta[a];
            let bound = if d > 0.0 && b[a] < self.last_brick[a] {
                ((b[a] + 1) << BRICK_SHIFT) as f32 - span.margin
            } else if d < 0.0 && b[a] > 0 {
                (b[a] << BRICK_SHIFT) as f32 + span.margin
            } else {
                continue;
            };
            exit = exit.min((bound + offset[a] - span.a[a]) / d);
        }
        if exit < span.j1 as f32 {
            // ceil(exit), exit >= 0 here since sample j lies inside the brick.
            let t = exit.max(0.0) as i64;
            let next = if (t as f32) < exit { t + 1 } else { t };
            (id, next.max(j + 1).min(span.j1))
        } else {
            (id, span.j1)
        }
    }

    /// Sum of samples `[j, end)`.
    #[inline(always)]
    fn sum_range(&self, span: &Span, j: i64, end: i64) -> f64 {
        let mut sum = 0.0f64;
        match self.interpolation {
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

    fn line_integral(&self, span: &Span) -> f64 {
        let s = self.sampler;
        let sum = match self.minmax {
            None => self.sum_range(span, span.j0, span.j1),
            Some(mm) => {
                let mut sum = 0.0;
                let mut j = span.j0;
                while j < span.j1 {
                    let (id, next) = self.brick_segment(mm, span, j);
                    // Adding the zeros of an all-zero brick changes no sum.
                    if mm.ranges[id] != (0.0, 0.0) {
                        sum += self.sum_range(span, j, next);
                    }
                    j = next;
                }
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

    /// Fold samples `[j, end)` into `(best, best_j)`; true once nothing can beat `best`.
    #[inline(always)]
    fn extreme_range<const MAX: bool>(&self, span: &Span, j: i64, end: i64, best: &mut (f32, i64)) {
        let better = |v: f32, b: f32| if MAX { v > b } else { v < b };
        match self.interpolation {
            Interpolation::Trilinear => {
                for j in j..end {
                    let v = self.sampler.trilinear(span.pos(j));
                    if better(v, best.0) {
                        *best = (v, j);
                    }
                }
            }
            Interpolation::Nearest => {
                for j in j..end {
                    let v = self.sampler.nearest(span.pos(j));
                    if better(v, best.0) {
                        *best = (v, j);
                    }
                }
            }
        }
    }

    /// MIP (`MAX`) or MinIP: the extreme over owned samples and where it first occurs.
    fn extreme<const MAX: bool>(&self, span: &Span) -> (f64, f32) {
        let better = |v: f32, b: f32| if MAX { v > b } else { v < b };
        let mut best = (
            if MAX {
                f32::NEG_INFINITY
            } else {
                f32::INFINITY
            },
            -1i64,
        );
        match self.minmax {
            None => self.extreme_range::<MAX>(span, span.j0, span.j1, &mut best),
            Some(mm) => {
                let stop_at = if MAX { self.extreme.1 } else { self.extreme.0 };
                let mut j = span.j0;
                while j < span.j1 && better(stop_at, best.0) {
                    let (id, next) = self.brick_segment(mm, span, j);
                    let r = mm.ranges[id];
                    // Skip unless something in this brick could be strictly better.
                    if better(if MAX { r.1 } else { r.0 }, best.0) {
                        self.extreme_range::<MAX>(span, j, next, &mut best);
                    }
                    j = next;
                }
            }
        }
        if best.1 < 0 {
            (
                if MAX {
                    f64::NEG_INFINITY
                } else {
                    f64::INFINITY
                },
                f32::NAN,
            )
        } else {
            (best.0 as f64, span.t(best.1) as f32)
        }
    }
}
