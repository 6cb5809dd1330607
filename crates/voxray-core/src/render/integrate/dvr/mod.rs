//! Direct volume rendering: emission-absorption through a transfer function, front to back,
//! to premultiplied RGBA.
//!
//! Each sample's opacity from the transfer function is given per `reference_step` of world
//! length and corrected for the length the sample stands for, `1 - (1 - a)^(w /
//! reference_step)`, so halving the step leaves the picture the same apart from sampling
//! error; the end samples stand for the pieces up to the box faces (or clip surfaces), so a
//! uniform slab of length L lets `(1 - a)^(L / reference_step)` through, exactly. Rays stop
//! once their opacity reaches `early_stop`. A back-to-front integrator gives the same picture
//! (tests compare them).
//!
//! Pre-integrated DVR composites segments between consecutive samples instead, from a table
//! of whole segments ([`PreIntegrated`]); the pieces from the box faces to the first and last
//! sample are constant-value pieces.
//!
//! With skipping on, DVR steps over blocks whose value range the transfer function maps to
//! zero opacity (a constant-time range-maximum over the lookup table); those samples would add
//! exactly nothing, so the picture is the same up to the rounding of the eight-sample chunks'
//! sums, which group the samples by the runs of visible blocks.
//!
//! The interior samples of a 1D function go through the vector kernels in chunks of eight
//! ([`chunks`], with the lane operations of [`lanes`]) where AVX2 runs.

#[cfg(all(target_arch = "x86_64", feature = "simd"))]
mod chunks;
#[cfg(all(target_arch = "x86_64", feature = "simd"))]
pub(crate) mod lanes;

use std::ops::ControlFlow;

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use crate::minmax::MinMaxGrid;
use crate::render::integrate::field::{normal, Field};
use crate::render::integrate::{ColorPixel, Integrator, Ray};
use crate::render::lighting::Lights;
use crate::render::look::{Classify, Dvr};
use crate::render::span::Span;
use crate::render::transfer::{AlphaRange, PreIntegrated, StepTable};
use crate::render::traversal::{BlockRef, Blocks, Level};
use crate::volume::Voxel;

/// The DVR integrator: one ray's compositing ([`DvrRay`]) and, when skipping, the blocks it
/// walks and which of them the transfer function leaves visible.
pub(crate) struct DvrIntegrator<'r, 's, 'a, T> {
    ray: DvrRay<'r, 's, 'a, T>,
    blocks: Option<Blocks<'s, 'a, T>>,
    visible: Option<Visible>,
}

impl<'r, 's, 'a, T: Voxel> DvrIntegrator<'r, 's, 'a, T> {
    /// DVR of `field` by `dvr` at sample distance `step`, looking along `forward`; `vector`
    /// when the interior chunks may take the AVX2 kernels.
    pub(crate) fn new(
        dvr: &'r Dvr,
        field: &'r Field<'s, 'a, T>,
        blocks: Option<Blocks<'s, 'a, T>>,
        step: f64,
        forward: DVec3,
        vector: bool,
    ) -> Self {
        let pre = match (&dvr.classify, dvr.preintegrated) {
            (Classify::Value(tf), true) => Some(PreIntegrated::new(tf, dvr.reference_step, step)),
            _ => None,
        };
        // A 1D function read sample by sample: compact interpolated tables, the interior
        // samples' (all one step long) with the opacity correction built in.
        let tables = match (&dvr.classify, &dvr.gradient_opacity, &pre) {
            (Classify::Value(tf), None, None) => {
                let ratio = (step / dvr.reference_step) as f32;
                Some(Tables {
                    interior: tf.for_step(ratio, dvr.lighting.is_none()),
                    base: tf.for_step(1.0, false),
                })
            }
            _ => None,
        };
        let alpha = match (&tables, &dvr.classify) {
            (Some(t), _) => t.base.alpha_range(),
            (None, Classify::Value(tf)) => tf.alpha_range(),
            (None, Classify::ValueGradient(tf)) => tf.alpha_range(),
        };
        let visible = blocks.map(|b| Visible::new(b.fine, b.coarse, &alpha));
        let ray = DvrRay {
            dvr,
            field,
            lights: dvr.lighting.map(|l| Lights::new(&l, forward)),
            pre,
            tables,
            vector,
            stop: Stopping::new(
                alpha.peak(),
                (step / dvr.reference_step) as f32,
                dvr.early_stop,
            ),
        };
        DvrIntegrator {
            ray,
            blocks,
            visible,
        }
    }

    /// Per fine block, whether the transfer function leaves it visible (when skipping): what
    /// the first hits' footprints list.
    pub(crate) fn visible_fine(&self) -> Option<&[bool]> {
        self.visible.as_ref().map(|v| v.fine.as_slice())
    }
}

impl<T: Voxel> Integrator for DvrIntegrator<'_, '_, '_, T> {
    type Pixel = ColorPixel;
    type Scratch = ();

    fn miss(&self) -> ColorPixel {
        ([0.0; 4], f32::NAN)
    }

    fn ray(&self, ray: &Ray, _: &mut ()) -> ColorPixel {
        let Some(span) = &ray.span else {
            return self.miss();
        };
        match (&self.blocks, &self.visible) {
            (Some(blocks), Some(visible)) => self.ray.skipping(blocks, visible, span, ray.entered),
            _ => self.ray.plain(span),
        }
    }
}

/// Per render, which blocks of the two skipping grids the transfer function leaves visible:
/// one table lookup per block up front instead of a range query at every block a ray enters.
pub(crate) struct Visible {
    pub fine: Vec<bool>,
    coarse: Vec<bool>,
}

impl Visible {
    fn new(fine: &MinMaxGrid, coarse: &MinMaxGrid, alpha: &AlphaRange) -> Self {
        // In parallel: one flag per block of the volume, on every render.
        let flags = |g: &MinMaxGrid| {
            g.ranges
                .par_iter()
                .with_min_len(1024)
                .map(|r| alpha.max_alpha(r.0, r.1) > 0.0)
                .collect()
        };
        Visible {
            fine: flags(fine),
            coarse: flags(coarse),
        }
    }

    #[inline(always)]
    fn get(&self, b: BlockRef) -> bool {
        match b.level {
            Level::Fine => self.fine[b.id],
            Level::Coarse => self.coarse[b.id],
        }
    }
}

/// The running state of one DVR ray, front to back: the premultiplied colour gathered so far
/// and the transmittance `T` (the opacity is `1 - T`). Laying a sample under is then one
/// multiply on the chain from sample to sample (`T *= 1 - a`), where the opacity form
/// (`A += (1 - A) a`) needs a subtract as well; a transparent sample changes nothing.
#[derive(Clone, Copy)]
struct Accum {
    rgb: [f32; 3],
    trans: f32,
    depth: f32,
    /// The next pre-integration piece to composite (pieces are numbered from -1).
    next_piece: i64,
    done: bool,
}

impl Accum {
    /// Premultiplied RGBA and depth.
    fn pixel(&self) -> ([f32; 4], f32) {
        let [r, g, b] = self.rgb;
        ([r, g, b, 1.0 - self.trans], self.depth)
    }
}

/// One DVR ray's integrator.
struct DvrRay<'r, 's, 'a, T> {
    dvr: &'r Dvr,
    field: &'r Field<'s, 'a, T>,
    lights: Option<Lights>,
    pre: Option<PreIntegrated>,
    /// 1D functions without gradient opacity or pre-integration.
    tables: Option<Tables>,
    /// Interior samples go through the vector kernels (trilinear, and the CPU has them).
    vector: bool,
    stop: Stopping,
}

/// How soon a DVR ray can reach its stopping opacity: every sample of one step lets at least
/// `1 - a_max` through (opacity correction and gradient opacity only lower a sample's
/// opacity, shading leaves it alone, and a pre-integrated piece is no more opaque than a
/// constant one at the largest opacity).
#[derive(Clone, Copy)]
struct Stopping {
    /// `ln(1 - a_max)` for one step: zero when no sample has opacity, `-inf` when one can be
    /// opaque.
    log_through: f32,
    /// The transmittance at which a ray stops, `1 - early_stop`.
    stop_at: f32,
    /// Above this transmittance a ray surely gets through two chunks (`stop_at / (1 -
    /// a_max)^16`), so its next batch is a whole one: a compare per batch instead of the
    /// horizon's logarithm.
    through_batch: f32,
    /// `ln stop_at` and `1 / log_through`: the horizon takes a subtraction and a multiply,
    /// not two divisions, on the chain from chunk to chunk.
    ln_stop: f32,
    per_log: f32,
}

impl Stopping {
    fn new(peak: f32, ratio: f32, early_stop: f32) -> Self {
        let through = (1.0 - peak.clamp(0.0, 1.0)).powf(ratio);
        let (log_through, stop_at) = (through.ln(), 1.0 - early_stop);
        Stopping {
            log_through,
            stop_at,
            through_batch: stop_at * (-log_through * 16.0).exp(),
            ln_stop: stop_at.ln(),
            per_log: 1.0 / log_through,
        }
    }

    /// Whether a ray of transmittance `trans` surely gets through the next sixteen samples.
    #[inline(always)]
    fn batch_through(&self, trans: f32) -> bool {
        trans > self.through_batch
    }

    /// About the number of samples within which a ray of transmittance `trans` does not
    /// stop, the largest `n` with `T (1 - a_max)^n > 1 - early_stop` (off by up to
    /// `0.06 / |ln(1 - a_max)|` from the rough logarithm, and end samples may stand for up to
    /// one and a half steps). Only how the walk hands runs over and how many chunks a batch
    /// gathers depend on it: no sample's colour, only (through the runs' pieces) the grouping
    /// of the chunks' sums, so the picture within float rounding, and never the thread count.
    #[inline]
    fn horizon(&self, trans: f32) -> i64 {
        if self.stop_at <= 0.0 || self.log_through == 0.0 {
            return i64::MAX;
        }
        if trans <= self.stop_at {
            return 0;
        }
        // ln(stop_at / trans) and ln(1 - a_max) are negative (`per_log` is -0 when a sample
        // can be opaque); the cast saturates.
        ((self.ln_stop - rough_ln(trans)) * self.per_log) as i64
    }
}

/// `ln x` for positive normal `x` within 0.06, from the float's bits (the exponent and the
/// mantissa read as a straight line between powers of two): no library call per visit, and
/// the horizon needs no more.
#[inline]
fn rough_ln(x: f32) -> f32 {
    let log2 = x.to_bits() as f32 * (1.0 / (1u32 << 23) as f32) - 127.0;
    log2 * std::f32::consts::LN_2
}

/// Samples a ray that can stop soon takes straight from its first hit (see
/// `DvrRay::skipping`).
const WINDOW: i64 = 48;

/// The tables of a 1D function for one render.
struct Tables {
    /// Interior samples: opacity corrected for one step, colour premultiplied when unshaded.
    interior: StepTable,
    /// The function itself, for the end samples (whose lengths differ).
    base: StepTable,
}

impl<T: Voxel> DvrRay<'_, '_, '_, T> {
    /// Straight RGBA per reference step at index position `p` of value `v`, and the gradient
    /// when one was needed.
    #[inline(always)]
    fn classify(&self, p: [f32; 3], v: f32) -> ([f32; 4], Vec3) {
        self.classify_by(p, v, false)
    }

    /// [`Self::classify`], a 1D function read on the pre-integration's grid when `on_grid`
    /// (the end pieces of a pre-integrated ray see the function its segments see).
    #[inline(always)]
    fn classify_by(&self, p: [f32; 3], v: f32, on_grid: bool) -> ([f32; 4], Vec3) {
        let d = self.dvr;
        let gradient = |c: [f32; 4]| {
            let wanted = c[3] > 0.0 || matches!(d.classify, Classify::ValueGradient(_));
            if wanted && d.needs_gradient() {
                return self.field.gradient(p);
            }
            Vec3::ZERO
        };
        let (mut c, g) = match &d.classify {
            Classify::Value(tf) => {
                let c = if on_grid {
                    tf.lookup_on_grid(v)
                } else {
                    tf.lookup(v)
                };
                (c, gradient(c))
            }
            Classify::ValueGradient(tf) => {
                let g = gradient([0.0; 4]);
                (tf.lookup(v, g.length()), g)
            }
        };
        if let Some(curve) = &d.gradient_opacity {
            c[3] *= curve.at(g.length());
        }
        (c, g)
    }

    /// Premultiplied RGBA of sample `j`, its opacity corrected for the length it stands for.
    #[inline(always)]
    fn sample(&self, span: &Span, j: i64) -> [f32; 4] {
        let p = span.pos(j);
        if let Some(tables) = &self.tables {
            let interior = j > 0 && j < span.n - 1;
            let v = self.field.value(p);
            let c = if interior {
                tables.interior.lookup(v)
            } else {
                tables.base.lookup(v)
            };
            if c[3] <= 0.0 {
                return [0.0; 4];
            }
            let (rgb, a) = if interior {
                match &self.lights {
                    None => return c,
                    Some(_) => ([c[0], c[1], c[2]], c[3]),
                }
            } else {
                let ratio = span.weight(j) / self.dvr.reference_step;
                ([c[0], c[1], c[2]], 1.0 - (1.0 - c[3]).powf(ratio as f32))
            };
            let rgb = match &self.lights {
                Some(l) => l.color(rgb, normal(self.field.gradient(p))),
                None => rgb,
            };
            return [rgb[0] * a, rgb[1] * a, rgb[2] * a, a];
        }
        let (c, g) = self.classify(p, self.field.value(p));
        if c[3] <= 0.0 {
            return [0.0; 4];
        }
        let a = 1.0 - (1.0 - c[3]).powf((span.weight(j) / self.dvr.reference_step) as f32);
        let rgb = match &self.lights {
            Some(l) => l.color([c[0], c[1], c[2]], normal(g)),
            None => [c[0], c[1], c[2]],
        };
        [rgb[0] * a, rgb[1] * a, rgb[2] * a, a]
    }

    /// Premultiplied RGBA of pre-integration piece `k`: `[t_in, t_0]` for `k = -1`, `[t_k,
    /// t_k+1]` for `0 <= k < n - 1`, `[t_n-1, t_out]` for `k = n - 1`.
    #[inline]
    fn piece(&self, pre: &PreIntegrated, span: &Span, k: i64) -> [f32; 4] {
        let ends = |k: i64, length: f64| -> [f32; 4] {
            let p = span.pos(k);
            let (c, g) = self.classify_by(p, self.field.value(p), true);
            if c[3] <= 0.0 || length <= 0.0 {
                return [0.0; 4];
            }
            let a = 1.0 - (1.0 - c[3]).powf((length / self.dvr.reference_step) as f32);
            let rgb = match &self.lights {
                Some(l) => l.color([c[0], c[1], c[2]], normal(g)),
                None => [c[0], c[1], c[2]],
            };
            [rgb[0] * a, rgb[1] * a, rgb[2] * a, a]
        };
        if k < 0 {
            return ends(0, span.t0 - span.t_in);
        }
        if k >= span.n - 1 {
            return ends(span.n - 1, span.t_out - span.t(span.n - 1));
        }
        let (pf, pb) = (span.pos(k), span.pos(k + 1));
        let mut c = pre.segment(self.field.value(pf), self.field.value(pb));
        if c[3] <= 0.0 {
            return [0.0; 4];
        }
        if self.dvr.needs_gradient() {
            let g = self.field.gradient(pb);
            if let Some(curve) = &self.dvr.gradient_opacity {
                let f = curve.at(g.length());
                c = c.map(|x| x * f);
            }
            if let Some(l) = &self.lights {
                c = l.premultiplied(c, normal(g));
            }
        }
        c
    }

    /// Front to back over samples `[j, end)` (or the pieces they bound).
    #[inline]
    fn composite(&self, span: &Span, j: i64, end: i64, acc: &mut Accum) {
        match (&self.pre, &self.tables) {
            (None, Some(tables)) => self.composite_tabled(tables, span, j, end, acc),
            (None, None) => {
                for j in j..end {
                    if self.add(self.sample(span, j), span.t(j), acc) {
                        return;
                    }
                }
            }
            (Some(pre), _) => {
                // Samples [j, end) bound pieces j - 1 ..= end - 1; piece k is the segment
                // ending at sample k + 1, so a brick takes pieces [j0 - 1, j1 - 1), and the
                // last brick the exit piece n - 1 too.
                let bound = if end == span.j1 && span.j1 < span.n {
                    end - 1
                } else {
                    end
                };
                for k in (j - 1).max(acc.next_piece)..bound {
                    acc.next_piece = k + 1;
                    let t = span.t((k + 1).min(span.n - 1));
                    if self.add(self.piece(pre, span, k), t, acc) {
                        return;
                    }
                }
            }
        }
    }

    /// Lay premultiplied `c` (at ray parameter `t`) under what `acc` holds; true (and `done`
    /// set) once the ray is opaque enough to stop.
    #[inline(always)]
    fn add(&self, c: [f32; 4], t: f64, acc: &mut Accum) -> bool {
        let before = acc.trans;
        for k in 0..3 {
            acc.rgb[k] += before * c[k];
        }
        acc.trans = before * (1.0 - c[3]);
        let alpha = 1.0 - acc.trans;
        if acc.depth.is_nan() && alpha >= 0.5 {
            acc.depth = t as f32;
        }
        acc.done = alpha >= self.dvr.early_stop;
        acc.done
    }

    /// [`Self::composite`] for a 1D function read from its tables: the end samples one by
    /// one, the interior in chunks of eight through the vector kernels where they run.
    fn composite_tabled(&self, tables: &Tables, span: &Span, j: i64, end: i64, acc: &mut Accum) {
        #[cfg(all(target_arch = "x86_64", feature = "simd"))]
        if self.vector {
            // The end samples go through the chunks too, their lanes patched (see
            // `end_lanes`): one by one, each would take six clamped trilinears for its
            // gradient, at the face.
            // SAFETY: `vector` is only set where AVX2 is available.
            unsafe { self.interior8(tables, span, j, end, acc) };
            return;
        }
        let mut j = j;
        while j < end {
            if j == 0 || j == span.n - 1 {
                if self.add(self.sample(span, j), span.t(j), acc) {
                    return;
                }
                j += 1;
                continue;
            }
            // Interior samples [j, stop).
            let stop = end.min(span.n - 1);
            for k in j..stop {
                if self.add(self.sample(span, k), span.t(k), acc) {
                    return;
                }
            }
            j = stop;
        }
    }

    fn start() -> Accum {
        Accum {
            rgb: [0.0; 3],
            trans: 1.0,
            depth: f32::NAN,
            next_piece: -1,
            done: false,
        }
    }

    fn plain(&self, span: &Span) -> ([f32; 4], f32) {
        if self.dvr.back_to_front {
            let mut px = [0f32; 4];
            for j in (span.j0..span.j1).rev() {
                let c = self.sample(span, j);
                for k in 0..4 {
                    px[k] = c[k] + (1.0 - c[3]) * px[k];
                }
            }
            return (px, f32::NAN);
        }
        let mut acc = Self::start();
        self.composite(span, span.j0, span.j1, &mut acc);
        acc.pixel()
    }

    /// Front to back over the blocks the transfer function does not leave transparent:
    /// skipped samples would add exactly nothing.
    fn skipping(
        &self,
        blocks: &Blocks<'_, '_, T>,
        visible: &Visible,
        span: &Span,
        hit: bool,
    ) -> ([f32; 4], f32) {
        // Skipped samples add exactly nothing; the runs of visible blocks are composited
        // in order, in batches of chunks.
        let mut acc = Self::start();
        let mut rest = *span;
        if hit && self.tables.is_some() && self.pre.is_none() && self.stop.horizon(1.0) < WINDOW {
            // A ray that can stop soon, at its first visible block, takes the samples there
            // straight (those in transparent blocks add exactly nothing): most stop within
            // them, and walking the blocks cost more than it saved.
            let end = (span.j0 + WINDOW).min(span.j1);
            self.composite(span, span.j0, end, &mut acc);
            if acc.done || end >= span.j1 {
                return acc.pixel();
            }
            rest.j0 = end;
        }
        let span = &rest;
        blocks.walk_runs(
            span,
            |b| visible.get(b),
            self.stop.horizon(acc.trans),
            |j, end| {
                self.composite(span, j, end, &mut acc);
                if acc.done {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(self.stop.horizon(acc.trans))
                }
            },
        );
        acc.pixel()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rough_ln_is_within_its_bound() {
        for k in 0..20000 {
            let x = 1e-6f32 * 1.001f32.powi(k);
            assert!((rough_ln(x) - x.ln()).abs() < 0.06, "{x}");
        }
    }

    /// Compositing samples of the largest opacity one by one from any transmittance, the ray
    /// stops just past the horizon (give or take the rough logarithm's error).
    #[test]
    fn the_horizon_bounds_when_a_ray_can_stop() {
        for (peak, ratio, early) in [
            (0.5f32, 1.0f32, 0.99f32),
            (0.02, 0.5, 0.99),
            (0.9, 0.5, 0.95),
        ] {
            let stop = Stopping::new(peak, ratio, early);
            let a = 1.0 - (1.0 - peak).powf(ratio);
            for start in [1.0f32, 0.5, 0.1, 0.02] {
                let h = stop.horizon(start);
                let mut trans = start;
                let mut n = 0i64;
                while 1.0 - trans < early {
                    trans *= 1.0 - a;
                    n += 1;
                }
                // n samples reach the stopping opacity, n - 1 do not; the rough logarithm
                // is off by up to 0.06 / |ln(1 - a)| samples.
                let slack = 1 + (0.06 / (1.0 - a).ln().abs()).ceil() as i64;
                assert!(
                    (h - (n - 1)).abs() <= slack,
                    "{peak} {ratio} {early} {start}: {h} vs {n}"
                );
            }
        }
        assert_eq!(Stopping::new(0.0, 1.0, 0.99).horizon(1.0), i64::MAX);
        assert_eq!(Stopping::new(0.5, 1.0, 1.0).horizon(1.0), i64::MAX);
        assert_eq!(Stopping::new(1.0, 1.0, 0.99).horizon(1.0), 0);
        assert_eq!(Stopping::new(0.5, 1.0, 0.99).horizon(0.005), 0);
    }
}
