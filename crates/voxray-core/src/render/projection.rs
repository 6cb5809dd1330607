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

    /// The brick holding sample position `p`, as `(linear id, brick coordinates)`.
    #[inline(always)]
    fn brick_of(&self, mm: &MinMaxGrid, p: [f32; 3]) -> (usize, [usize; 3]) {
        let b = self.sampler.cell(p).map(|c| c >> BRICK_SHIFT);
        ((b[2] * mm.bricks[1] + b[1]) * mm.bricks[0] + b[0], b)
    }

    /// The next sample to look at after deciding to skip brick `b` at sample `j`.
    ///
    /// Steps to one sample before the computed exit, so rounding can never skip a sample that
    /// lies in the next brick; that one sample is then checked as usual.
    #[inline]
    fn skip_brick(&self, span: &Span, j: i64, b: [usize; 3]) -> i64 {
        let mut exit = f32::INFINITY;
        let offset = self.sampler.offset();
        for a in 0..3 {
            let d = span.delta[a];
            let bound = if d > 0.0 && b[a] < self.last_brick[a] {
                ((b[a] + 1) << BRICK_SHIFT) as f32
            } else if d < 0.0 && b[a] > 0 {
                (b[a] << BRICK_SHIFT) as f32
            } else {
                continue;
            };
            exit = exit.min((bound + offset[a] - span.a[a]) / d);
        }
        if exit.is_finite() {
            (exit.ceil() as i64 - 1).max(j + 1)
        } else {
            span.j1
        }
    }

    fn line_integral(&self, span: &Span) -> f64 {
        let s = self.sampler;
        let mut sum = 0.0f64;
        let mut j = span.j0;
        let mut current = (usize::MAX, false);
        while j < span.j1 {
            let p = span.pos(j);
            if let Some(mm) = self.minmax {
                let (id, b) = self.brick_of(mm, p);
                if id != current.0 {
                    current = (id, mm.ranges[id] == (0.0, 0.0));
                }
                if current.1 {
                    j = self.skip_brick(span, j, b);
                    continue;
                }
            }
            sum += s.sample(p, self.interpolation) as f64;
            j += 1;
        }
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

    /// MIP (`MAX`) or MinIP: the extreme over owned samples and where it first occurs.
    fn extreme<const MAX: bool>(&self, span: &Span) -> (f64, f32) {
        let s = self.sampler;
        let better = |v: f32, best: f32| if MAX { v > best } else { v < best };
        let mut best = if MAX {
            f32::NEG_INFINITY
        } else {
            f32::INFINITY
        };
        let mut best_j = -1i64;
        let stop_at = if MAX { self.extreme.1 } else { self.extreme.0 };
        let mut current = (usize::MAX, 0.0f32);
        let mut j = span.j0;
        while j < span.j1 {
            let p = span.pos(j);
            if let Some(mm) = self.minmax {
                let (id, b) = self.brick_of(mm, p);
                if id != current.0 {
                    let r = mm.ranges[id];
                    current = (id, if MAX { r.1 } else { r.0 });
                }
                // Nothing in this brick can be strictly better than what we hold.
                if !better(current.1, best) {
                    j = self.skip_brick(span, j, b);
                    continue;
                }
            }
            let v = s.sample(p, self.interpolation);
            if better(v, best) {
                best = v;
                best_j = j;
                if self.minmax.is_some() && !better(stop_at, best) {
                    break;
                }
            }
            j += 1;
        }
        if best_j < 0 {
            (
                if MAX {
                    f64::NEG_INFINITY
                } else {
                    f64::INFINITY
                },
                f32::NAN,
            )
        } else {
            (best as f64, span.t(best_j) as f32)
        }
    }
}
