//! MIP and MinIP: the extreme sample along the ray and the ray parameter where it first
//! occurs (ties go to the first sample, so the depth is well defined).
//!
//! With skipping, a ray jumps over blocks whose bound cannot beat the running maximum (the
//! mirror for MinIP) and stops once it holds the grid's largest value; within a kept block,
//! each trilinear cell's corner bound ([`CellBounds`]) says whether its sample can win. Under
//! parallel rays the plan may take the blocks in object order instead ([`Footprints`]): a tile
//! of pixels goes through the blocks that its footprint meets, best bound first, each visited
//! only on the pixels whose running extreme it can still beat. Either way a sample is skipped
//! only when it cannot be the answer, so the picture and the depth are those of the plain
//! loop, to the bit.

use crate::minmax::CellBounds;
use crate::render::integrate::{Integrator, ProjectionPixel, Ray};
use crate::render::span::Span;
use crate::render::traversal::footprint::Footprints;
use crate::render::traversal::{Blocks, Walk};
use crate::render::{Mode, Partial, TILE};
#[cfg(all(target_arch = "x86_64", feature = "simd"))]
use crate::sampling::avx2;
use crate::sampling::{Interpolation, Sampler};
use crate::volume::Voxel;

/// The extreme integrator: MIP (`MAX`) or MinIP.
pub(crate) struct Extreme<'s, 'a, T, const MAX: bool> {
    pub sampler: &'s Sampler<'a, T>,
    pub interpolation: Interpolation,
    /// Samples go through the vector kernels in chunks of eight.
    pub vector: bool,
    /// The skipping blocks, when skipping.
    pub blocks: Option<Blocks<'s, 'a, T>>,
    /// Per-cell corner extremes (trilinear sampling, when skipping).
    pub cells: Option<&'s CellBounds<T>>,
    /// The grid's least and greatest value (from the blocks; infinite without them).
    extreme: (f32, f32),
}

/// What an extreme integration keeps from ray to ray within a task.
#[derive(Default)]
pub(crate) struct Hints {
    /// The depths of the pixels to the left and above within the tile: hints where a
    /// pixel's extreme lies. They come from the tile's own order, so they cannot make the
    /// image depend on threads.
    near: Near,
    /// Per-pixel state of an object-order tile, kept so that tiles do not allocate.
    tile: TileState,
}

struct Near {
    above: [f32; TILE],
    left: f32,
}

impl Default for Near {
    fn default() -> Self {
        Near {
            above: [f32::NAN; TILE],
            left: f32::NAN,
        }
    }
}

/// An object-order tile's pixels: their walks, running extremes, and whether a pixel takes
/// the ray-order walk instead.
#[derive(Default)]
struct TileState {
    walks: Vec<Option<Walk>>,
    best: Vec<(f32, i64)>,
    walked: Vec<bool>,
}

impl<'s, 'a, T: Voxel, const MAX: bool> Extreme<'s, 'a, T, MAX> {
    /// The integrator over `sampler`; the grid's extremes come from the blocks' ranges.
    pub(crate) fn new(
        sampler: &'s Sampler<'a, T>,
        interpolation: Interpolation,
        vector: bool,
        blocks: Option<Blocks<'s, 'a, T>>,
        cells: Option<&'s CellBounds<T>>,
    ) -> Self {
        let extreme = blocks.map_or((f32::NEG_INFINITY, f32::INFINITY), |b| {
            b.fine
                .ranges
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), r| {
                    (lo.min(r.0), hi.max(r.1))
                })
        });
        Extreme {
            sampler,
            interpolation,
            vector,
            blocks,
            cells,
            extreme,
        }
    }

    /// Sample `j` of `span`, as the integration takes it.
    #[inline]
    fn probe(&self, span: &Span, j: i64) -> f32 {
        self.sampler.sample(span.pos(j), self.interpolation)
    }

    /// Fold samples `[j, end)` into `(best, best_j)`: a sample wins if it is strictly better,
    /// or equal and earlier (the probe may have set `best` from a later sample).
    #[inline(always)]
    pub(crate) fn extreme_range(&self, span: &Span, j: i64, end: i64, best: &mut (f32, i64)) {
        let better = |v: f32, b: f32| if MAX { v > b } else { v < b };
        match self.interpolation {
            Interpolation::Trilinear if self.cells.is_some() => {
                let cb = self.cells.unwrap_or_else(|| unreachable!());
                let scan = |j: i64, best: &mut (f32, i64)| {
                    let ties = j < best.1;
                    let (c, f, base) = self.sampler.locate(span.pos(j));
                    // One read says whether anything in this cell can beat the holder.
                    let bound = cb.values[(c[2] * cb.dims[1] + c[1]) * cb.dims[0] + c[0]].to_f32();
                    let beyond = if MAX { bound > best.0 } else { bound < best.0 };
                    if !(beyond || ties && bound == best.0) {
                        return;
                    }
                    let v = self.sampler.trilinear_in(base, f);
                    if better(v, best.0) || (ties && v == best.0) {
                        *best = (v, j);
                    }
                };
                #[cfg(all(target_arch = "x86_64", feature = "simd"))]
                if self.vector {
                    // Eight cell bounds at once; only the lanes that could win are scanned.
                    let mut j = j;
                    let mut values = [0f32; avx2::LANES];
                    while j < end {
                        let m = (end - j).min(avx2::LANES as i64);
                        let ray = (span.a, span.delta);
                        // SAFETY: `vector` holds only where the kernels run on this grid, and
                        // the cell bounds are no longer than the grid.
                        let lanes = unsafe {
                            self.sampler.beyond8::<MAX>(
                                &cb.values, cb.dims, ray, j, m as usize, best.0, best.1,
                            )
                        };
                        match lanes {
                            // Many lanes could win: all eight values at once, folded in order
                            // (equal to the one-by-one scan: a value never exceeds its bound).
                            Some(bits)
                                if bits.count_ones() >= 3
                                    && unsafe {
                                        // SAFETY: as above.
                                        self.sampler.trilinear8(
                                            span.a,
                                            span.delta,
                                            j,
                                            j + m - 1,
                                            &mut values,
                                        )
                                    } =>
                            {
                                let mut bits = bits;
                                while bits != 0 {
                                    let lane = bits.trailing_zeros() as usize;
                                    let (v, k) = (values[lane], j + lane as i64);
                                    let ties = k < best.1;
                                    if better(v, best.0) || (ties && v == best.0) {
                                        *best = (v, k);
                                    }
                                    bits &= bits - 1;
                                }
                            }
                            Some(mut bits) => {
                                while bits != 0 {
                                    scan(j + bits.trailing_zeros() as i64, best);
                                    bits &= bits - 1;
                                }
                            }
                            None => (j..j + m).for_each(|k| scan(k, best)),
                        }
                        j += m;
                    }
                    return;
                }
                for j in j..end {
                    scan(j, best);
                }
            }
            Interpolation::Trilinear => {
                for j in j..end {
                    let ties = j < best.1;
                    if let Some(v) = self
                        .sampler
                        .trilinear_beyond::<MAX>(span.pos(j), best.0, ties)
                    {
                        if better(v, best.0) || (ties && v == best.0) {
                            *best = (v, j);
                        }
                    }
                }
            }
            Interpolation::Nearest => {
                for j in j..end {
                    let v = self.sampler.nearest(span.pos(j));
                    if better(v, best.0) || (v == best.0 && j < best.1) {
                        *best = (v, j);
                    }
                }
            }
        }
    }

    /// MIP (`MAX`) or MinIP: the extreme over owned samples and where it first occurs.
    ///
    /// `hint` holds ray parameters where the extreme may lie (the neighbouring pixels'); they
    /// are probed first, which only makes skipping start earlier.
    fn extreme(&self, span: &Span, hint: [f32; 2]) -> (f64, f32) {
        let better = |v: f32, b: f32| if MAX { v > b } else { v < b };
        let none = if MAX {
            f32::NEG_INFINITY
        } else {
            f32::INFINITY
        };
        // best_j = j1 means "no sample yet": every sample is earlier than it.
        let mut best = (none, span.j1);
        match &self.blocks {
            None => self.extreme_range(span, span.j0, span.j1, &mut best),
            Some(blocks) => {
                // Probe the hinted samples first: real samples of this ray, so a lower bound
                // (upper for MinIP) on the answer that lets blocks be skipped from the start.
                for h in hint {
                    if h.is_finite() && span.j1 > span.j0 {
                        let j = (((h as f64 - span.t0) / span.step).round() as i64)
                            .clamp(span.j0, span.j1 - 1);
                        let v = self.sampler.sample(span.pos(j), self.interpolation);
                        if better(v, best.0) || (v == best.0 && j < best.1) {
                            best = (v, j);
                        }
                    }
                }
                let stop_at = if MAX { self.extreme.1 } else { self.extreme.0 };
                let best = std::cell::Cell::new(best);
                blocks.walk(
                    span,
                    // Something here could be strictly better, or as good and earlier.
                    |block, j| {
                        let (b, bj) = best.get();
                        let edge = if MAX { block.range.1 } else { block.range.0 };
                        better(edge, b) || (edge == b && j < bj)
                    },
                    |j, end| {
                        let mut b = best.get();
                        self.extreme_range(span, j, end, &mut b);
                        best.set(b);
                    },
                    // Stop once the grid's extreme is held and no later sample can tie earlier.
                    |j| {
                        let (b, bj) = best.get();
                        better(stop_at, b) || j < bj
                    },
                );
                return finish(best.get(), span, none);
            }
        }
        finish(best, span, none)
    }

    /// The pixels of tile `t` (rows from `r0`, columns `c0..c0 + cols`), whose rays are
    /// `rays` (row-major over the tile).
    #[allow(clippy::too_many_arguments)]
    fn footprint_tile(
        &self,
        fp: &Footprints,
        t: usize,
        (r0, c0): (usize, usize),
        cols: usize,
        rays: &[Ray],
        state: &mut TileState,
        out: &mut [ProjectionPixel],
    ) {
        let better = |v: f32, b: f32| if MAX { v > b } else { v < b };
        let none = if MAX {
            f32::NEG_INFINITY
        } else {
            f32::INFINITY
        };
        let TileState {
            walks,
            best,
            walked,
        } = state;
        walks.clear();
        walks.extend(
            rays.iter()
                .map(|r| r.span.as_ref().map(|s| Walk::new(s, self.sampler.offset()))),
        );
        // Each pixel starts from its first sample: a real sample, so a bound to beat, and
        // nothing can tie it earlier. A NaN there (it never wins) bounds nothing: such a
        // pixel takes the ray-order walk instead.
        walked.clear();
        walked.resize(rays.len(), false);
        best.clear();
        best.extend(
            rays.iter()
                .zip(walked.iter_mut())
                .map(|(r, walked)| match &r.span {
                    Some(s) if s.j1 > s.j0 => {
                        let v = self.probe(s, s.j0);
                        if v.is_nan() {
                            *walked = true;
                            (none, s.j1)
                        } else {
                            (v, s.j0)
                        }
                    }
                    Some(s) => (none, s.j1),
                    None => (none, 0),
                }),
        );
        // Settled against `edge`: nothing bounded by it (or worse) can change the pixel.
        let settled = |b: &(f32, i64), s: &Option<Span>, walked: bool, edge: f32| match s {
            Some(s) if s.j1 > s.j0 && !walked => better(b.0, edge) || (b.0 == edge && b.1 == s.j0),
            _ => true,
        };
        let rows = rays.len() / cols.max(1);
        for (k, piece) in fp.listed(t).enumerate() {
            let edge = piece.edge;
            if k % 8 == 0
                && (best.iter().zip(rays).zip(walked.iter()))
                    .all(|((b, r), &w)| settled(b, &r.span, w, edge))
            {
                break;
            }
            let [pc0, pc1, pr0, pr1] = piece.rect;
            let (ra, rb) = (pr0.max(r0), (pr1 + 1).min(r0 + rows));
            let (ca, cb) = (pc0.max(c0), (pc1 + 1).min(c0 + cols));
            for row in ra..rb {
                for col in ca..cb {
                    let i = (row - r0) * cols + (col - c0);
                    let b = best[i];
                    let (Some(span), Some(walk)) = (&rays[i].span, &walks[i]) else {
                        continue;
                    };
                    if walked[i] {
                        continue;
                    }
                    if !(better(edge, b.0) || (edge == b.0 && b.1 > span.j0)) {
                        continue;
                    }
                    let (ja, jb) = walk.samples_in(span, piece.lo, piece.hi);
                    if ja >= jb || !(better(edge, b.0) || ja < b.1) {
                        continue;
                    }
                    self.extreme_range(span, ja, jb, &mut best[i]);
                }
            }
        }
        for (((o, &(v, j)), r), &w) in out.iter_mut().zip(best.iter()).zip(rays).zip(walked.iter())
        {
            let (v, d) = match &r.span {
                Some(s) if w => self.extreme(s, [f32::NAN; 2]),
                Some(s) if j < s.j1 => (v as f64, s.t(j) as f32),
                _ => (none as f64, f32::NAN),
            };
            *o = (v, d, r.chord as f32);
        }
    }
}

impl<T: Voxel, const MAX: bool> Integrator for Extreme<'_, '_, T, MAX> {
    type Pixel = ProjectionPixel;
    type Scratch = Hints;

    fn miss(&self) -> ProjectionPixel {
        let mode = if MAX { Mode::Mip } else { Mode::Minip };
        (Partial::empty_value(mode), f32::NAN, 0.0)
    }

    fn begin_tile(&self, hints: &mut Hints) {
        hints.near = Near::default();
    }

    fn ray(&self, ray: &Ray, hints: &mut Hints) -> ProjectionPixel {
        let near = &mut hints.near;
        if ray.col == 0 {
            near.left = f32::NAN;
        }
        let up = near.above[ray.col];
        let (v, depth, chord) = match &ray.span {
            None => self.miss(),
            Some(span) => {
                let (v, depth) = self.extreme(span, [near.left, up]);
                (v, depth, ray.chord as f32)
            }
        };
        (near.left, near.above[ray.col]) = (depth, depth);
        (v, depth, chord)
    }

    fn tile(
        &self,
        fp: &Footprints,
        t: usize,
        corner: (usize, usize),
        cols: usize,
        rays: &[Ray],
        hints: &mut Hints,
        out: &mut [ProjectionPixel],
    ) {
        self.footprint_tile(fp, t, corner, cols, rays, &mut hints.tile, out);
    }
}

/// The extreme and its ray parameter, or the identity and NaN when no sample was taken.
#[inline]
fn finish((v, j): (f32, i64), span: &Span, none: f32) -> (f64, f32) {
    if j >= span.j1 {
        (none as f64, f32::NAN)
    } else {
        (v as f64, span.t(j) as f32)
    }
}
