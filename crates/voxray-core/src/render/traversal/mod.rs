//! Walking a ray through the skipping blocks of a volume (the two-level min/max grids of
//! [`crate::minmax`]): the blocks it crosses in order, a 3D DDA, and the runs of samples in the
//! blocks a visitor keeps. The ray-order traversal; [`footprint`] is the object-order one.

pub(crate) mod footprint;

use std::ops::ControlFlow;

use crate::minmax::MinMaxGrid;
use crate::render::span::Span;
#[cfg(all(target_arch = "x86_64", feature = "simd"))]
use crate::sampling::avx2;
use crate::sampling::Sampler;
use crate::volume::Voxel;

/// A long run of kept blocks goes to its visitor in pieces of whole multiples of this many
/// samples (see [`Blocks::walk_runs`]), so that a visitor working in chunks of eight samples,
/// or batches of four chunks, gets full ones.
pub(crate) const RUN_QUANTUM: i64 = 32;

/// The fewest samples a walk gathers in fine blocks before it hands a piece of a long run
/// over: pieces cost a visit each. Runs of coarse blocks are not cut: where a coarse run
/// starts depends on where the ray's walk started (a DVR ray in object order starts at its
/// first visible fine block), and the pieces, whose chunks round their sums, must not.
const MIN_RUN: i64 = 32;

/// Per ray, what the block walk needs: where sample 0 sits in the block's index space, the
/// reciprocal steps, and per axis `eps`, a bound (in samples) on how far a computed crossing
/// of that axis's faces and a sample's rounded position can disagree.
pub(crate) struct Walk {
    start: [f32; 3],
    inv_delta: [f32; 3],
    forward: [bool; 3],
    eps: [f32; 3],
}

impl Walk {
    #[inline]
    pub(crate) fn new(span: &Span, offset: [f32; 3]) -> Self {
        let inv = |d: f32| if d != 0.0 { 1.0 / d } else { 0.0 };
        let inv_delta = [inv(span.delta[0]), inv(span.delta[1]), inv(span.delta[2])];
        // Position rounding (span.margin, index units) seen in samples along each axis, plus a
        // few ulps of the largest parameter for the face computation itself; doubled for
        // safety. Per axis: along an axis the rays barely move, the rounding spans many
        // samples, but only near that axis's own faces, which such a ray rarely crosses. One
        // bound for all axes (the largest) made every face as uncertain, and near-axial views
        // of a rotated grid visited every sample.
        let ulps = 4.0 * f32::EPSILON * (span.j1 as f32 + 1.0);
        let eps = inv_delta.map(|v| 2.0 * (span.margin * v.abs() + ulps) + 1e-6);
        Walk {
            start: [
                span.a[0] - offset[0],
                span.a[1] - offset[1],
                span.a[2] - offset[2],
            ],
            inv_delta,
            forward: [
                span.delta[0] > 0.0,
                span.delta[1] > 0.0,
                span.delta[2] > 0.0,
            ],
            eps,
        }
    }

    /// The samples of `span` whose cells lie in the box `[lo, hi)` (index space relative to
    /// the walk's offset), give or take the samples within `eps` of its faces (each axis's
    /// own): the run the walk would visit if it kept that block. Empty when `start >= end`.
    #[inline]
    pub(crate) fn samples_in(&self, span: &Span, lo: [f32; 3], hi: [f32; 3]) -> (i64, i64) {
        let (mut t0, mut t1) = (f32::NEG_INFINITY, f32::INFINITY);
        for a in 0..3 {
            let s = self.start[a];
            if span.delta[a] == 0.0 {
                // Every sample sits at `start` on this axis, exactly.
                if !(s >= lo[a] && s < hi[a]) {
                    return (0, 0);
                }
                continue;
            }
            let (ta, tb) = (
                (lo[a] - s) * self.inv_delta[a],
                (hi[a] - s) * self.inv_delta[a],
            );
            let (near, far) = if self.forward[a] { (ta, tb) } else { (tb, ta) };
            t0 = t0.max(near - self.eps[a]);
            t1 = t1.min(far + self.eps[a]);
        }
        let start = if t0 == f32::NEG_INFINITY {
            span.j0
        } else {
            ceil_to(t0, span.j1).max(span.j0)
        };
        let end = if t1 == f32::INFINITY {
            span.j1
        } else {
            ceil_to(t1, span.j1)
        };
        (start, end)
    }
}

/// The [`Walk`]s of a tile's parallel rays laid out lane-wise, for [`Walks::samples_in8`]:
/// one `inv_delta` (parallel rays share `delta`), per ray the start, `eps` and span ends.
#[cfg(all(target_arch = "x86_64", feature = "simd"))]
pub(crate) struct Walks {
    start: [Vec<f32>; 3],
    eps: [Vec<f32>; 3],
    j0: Vec<f32>,
    j1: Vec<f32>,
    inv_delta: [f32; 3],
    forward: [bool; 3],
    /// Axes along which the rays do not move (`delta` zero).
    flat: [bool; 3],
}

#[cfg(all(target_arch = "x86_64", feature = "simd"))]
impl Walks {
    /// The walks of `spans` (with `walks[i]` made from `spans[i]`), or `None` unless the
    /// AVX2 kernels may run (`vector`) and the rays all share one `delta`. Lanes of missing
    /// rays hold zeros.
    pub(crate) fn new(
        spans: &[Option<Span>],
        walks: &[Option<Walk>],
        vector: bool,
    ) -> Option<Self> {
        if !vector {
            return None;
        }
        let first = spans.iter().flatten().next()?;
        let delta = first.delta.map(f32::to_bits);
        if spans
            .iter()
            .flatten()
            .any(|s| s.delta.map(f32::to_bits) != delta)
        {
            return None;
        }
        let w0 = Walk::new(first, [0.0; 3]);
        // Eight lanes may read past the last ray.
        let n = spans.len() + avx2::LANES;
        let mut out = Walks {
            start: [vec![0.0; n], vec![0.0; n], vec![0.0; n]],
            eps: [vec![0.0; n], vec![0.0; n], vec![0.0; n]],
            j0: vec![0.0; n],
            j1: vec![0.0; n],
            inv_delta: w0.inv_delta,
            forward: w0.forward,
            flat: first.delta.map(|d| d == 0.0),
        };
        for (i, (span, walk)) in spans.iter().zip(walks).enumerate() {
            if let (Some(span), Some(walk)) = (span, walk) {
                for a in 0..3 {
                    out.start[a][i] = walk.start[a];
                    out.eps[a][i] = walk.eps[a];
                }
                // Exact: a ray has at most `MAX_SAMPLES_PER_RAY` (4e6 < 2^24) samples.
                out.j0[i] = span.j0 as f32;
                out.j1[i] = span.j1 as f32;
            }
        }
        Some(out)
    }

    /// [`Walk::samples_in`] of the rays `i .. i + 8` for the box `[lo, hi)`, by the same
    /// operations: the lanes whose run is not empty (bit `lane`) and each lane's first sample.
    ///
    /// # Safety
    /// AVX2 must be available (which [`Walks::new`] was told); `i + 8` at most the number of
    /// rays plus eight.
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn samples_in8(
        &self,
        i: usize,
        lo: [f32; 3],
        hi: [f32; 3],
    ) -> (u32, [i32; avx2::LANES]) {
        use std::arch::x86_64::*;
        debug_assert!(i + avx2::LANES <= self.j0.len());
        // SAFETY: every vector holds the rays plus eight lanes, and `i + 8` is within them.
        let at = |v: &[f32]| unsafe { _mm256_loadu_ps(v.as_ptr().add(i)) };
        let f = _mm256_set1_ps;
        let (mut t0, mut t1) = (f(f32::NEG_INFINITY), f(f32::INFINITY));
        let mut ok = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
        for a in 0..3 {
            let s = at(&self.start[a]);
            if self.flat[a] {
                let inside = _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GE_OQ>(s, f(lo[a])),
                    _mm256_cmp_ps::<_CMP_LT_OQ>(s, f(hi[a])),
                );
                ok = _mm256_and_ps(ok, inside);
                continue;
            }
            let inv = f(self.inv_delta[a]);
            let ta = _mm256_mul_ps(_mm256_sub_ps(f(lo[a]), s), inv);
            let tb = _mm256_mul_ps(_mm256_sub_ps(f(hi[a]), s), inv);
            let (near, far) = if self.forward[a] { (ta, tb) } else { (tb, ta) };
            let eps = at(&self.eps[a]);
            // Neither is NaN, so these are `f32::max` and `f32::min`.
            t0 = _mm256_max_ps(t0, _mm256_sub_ps(near, eps));
            t1 = _mm256_min_ps(t1, _mm256_add_ps(far, eps));
        }
        let (j0, j1) = (at(&self.j0), at(&self.j1));
        // `ceil_to`: NaN and negatives to 0, then at most j1, then up to an integer.
        let ceil_to =
            |t: __m256| _mm256_ceil_ps(_mm256_min_ps(_mm256_max_ps(t, _mm256_setzero_ps()), j1));
        let start = _mm256_blendv_ps(
            _mm256_max_ps(ceil_to(t0), j0),
            j0,
            _mm256_cmp_ps::<_CMP_EQ_OQ>(t0, f(f32::NEG_INFINITY)),
        );
        let end = _mm256_blendv_ps(
            ceil_to(t1),
            j1,
            _mm256_cmp_ps::<_CMP_EQ_OQ>(t1, f(f32::INFINITY)),
        );
        let hit = _mm256_and_ps(ok, _mm256_cmp_ps::<_CMP_LT_OQ>(start, end));
        let mut first = [0i32; avx2::LANES];
        // SAFETY: `first` holds eight i32.
        unsafe {
            _mm256_storeu_si256(
                first.as_mut_ptr() as *mut __m256i,
                _mm256_cvttps_epi32(start),
            )
        };
        (_mm256_movemask_ps(hit) as u32, first)
    }
}

/// Which grid of the two-level walk a block belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Level {
    Fine,
    Coarse,
}

/// A block the walk is about to enter: its grid, its index there (x fastest) and its range.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BlockRef {
    pub level: Level,
    pub id: usize,
    pub range: (f32, f32),
}

/// `ceil(t)` as a sample index, clamped into `[0, j1]`.
#[inline(always)]
fn ceil_to(t: f32, j1: i64) -> i64 {
    let t = if t > 0.0 { t } else { 0.0 };
    let hi = j1 as f32;
    let t = if t < hi { t } else { hi };
    // SAFETY: t is finite (a NaN fails `t > 0` and becomes 0) and in [0, j1], with j1 below
    // MAX_SAMPLES_PER_RAY, so the conversion is in range.
    let i = unsafe { t.to_int_unchecked::<i64>() };
    if (i as f32) < t {
        i + 1
    } else {
        i
    }
}

/// The skipping blocks a ray walks: the fine and coarse min/max grids of the grid that
/// `sampler` reads (positions are in its index space).
pub(crate) struct Blocks<'s, 'a, T> {
    pub sampler: &'s Sampler<'a, T>,
    pub fine: &'s MinMaxGrid,
    pub coarse: &'s MinMaxGrid,
}

impl<T> Clone for Blocks<'_, '_, T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T> Copy for Blocks<'_, '_, T> {}

impl<'s, 'a, T: Voxel> Blocks<'s, 'a, T> {
    /// Walk the blocks of `mm` that the samples `[j0, j1)` pass through, in order (a 3D DDA),
    /// calling `visit(j, end)` on the runs of samples in blocks that `keep(block, j)` accepts;
    /// `go_on(j)` false stops.
    ///
    /// Block faces are crossed at sample parameters computed afresh at each step (no drift),
    /// within `walk.eps` samples (those of the face's axis). A sample that close to a face may
    /// belong to either block, so it is visited if either is kept: a kept block's run reaches
    /// `eps` past its exit and a skipped block's run stops `eps` short of it. Skipping is
    /// therefore exact.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn walk_blocks(
        &self,
        mm: &MinMaxGrid,
        span: &Span,
        walk: &Walk,
        (j0, j1): (i64, i64),
        level: Level,
        keep: &impl Fn(BlockRef, i64) -> bool,
        visit: &mut impl FnMut(i64, i64),
        go_on: &impl Fn(i64) -> bool,
    ) {
        let sh = mm.shift;
        let c = self.sampler.cell(span.pos(j0));
        let mut b = [c[0] >> sh, c[1] >> sh, c[2] >> sh];
        // The parameter (in samples) where the ray leaves block coordinate `bi` along axis a.
        let face = |a: usize, bi: usize| -> f32 {
            if walk.forward[a] {
                if bi >= mm.last[a] {
                    return f32::INFINITY;
                }
                ((((bi as i32) + 1) << sh) as f32 - walk.start[a]) * walk.inv_delta[a]
            } else {
                if bi == 0 || span.delta[a] == 0.0 {
                    return f32::INFINITY;
                }
                ((((bi as i32) << sh) as f32) - walk.start[a]) * walk.inv_delta[a]
            }
        };
        let mut tn = [face(0, b[0]), face(1, b[1]), face(2, b[2])];
        let mut j = j0;
        loop {
            // The axis of the nearest face, ties to the lower axis; written to compile to
            // conditional moves (which face comes next is unpredictable).
            let a01 = (tn[1] < tn[0]) as usize;
            let a = if tn[2] < tn[a01] { 2 } else { a01 };
            let t_exit = tn[a];
            let id = (b[2] * mm.blocks[1] + b[1]) * mm.blocks[0] + b[0];
            let block = BlockRef {
                level,
                id,
                range: mm.ranges[id],
            };
            let kept = keep(block, j);
            let end = if t_exit.is_finite() {
                ceil_to(
                    if kept {
                        t_exit + walk.eps[a]
                    } else {
                        t_exit - walk.eps[a]
                    },
                    j1,
                )
            } else {
                j1
            };
            if end > j {
                if kept {
                    visit(j, end);
                }
                j = end;
            }
            if j >= j1 || !t_exit.is_finite() || !go_on(j) {
                break;
            }
            if walk.forward[a] {
                b[a] += 1;
            } else {
                b[a] -= 1;
            }
            tn[a] = face(a, b[a]);
        }
    }

    /// The two-level walk: coarse blocks first, then the fine blocks inside each coarse block
    /// that `keep` accepts.
    #[inline(always)]
    pub(crate) fn walk(
        &self,
        span: &Span,
        keep: impl Fn(BlockRef, i64) -> bool,
        mut visit: impl FnMut(i64, i64),
        go_on: impl Fn(i64) -> bool,
    ) {
        let walk = Walk::new(span, self.sampler.offset());
        let mut inner = |j: i64, end: i64| {
            self.walk_blocks(
                self.fine,
                span,
                &walk,
                (j, end),
                Level::Fine,
                &keep,
                &mut visit,
                &go_on,
            );
        };
        self.walk_blocks(
            self.coarse,
            span,
            &walk,
            (span.j0, span.j1),
            Level::Coarse,
            &keep,
            &mut inner,
            &go_on,
        );
    }

    /// [`Self::walk_blocks`] for stateless `keep` (one that does not depend on what was
    /// visited): consecutive kept blocks make one run, so `visit(j, end)` is called once per
    /// run of kept blocks and a run's end is worked out only where it meets a skipped block.
    /// The samples visited are those the block-by-block walk visits. `visit` breaks to stop
    /// the walk (this function breaks then too), or goes on with its horizon: the number of
    /// samples within which it surely will not stop (`horizon` before the first visit).
    ///
    /// A run of fine blocks longer than the horizon (and than [`MIN_RUN`]) is handed over in
    /// pieces of whole [`RUN_QUANTUM`]s, counted from the run's start, as the walk reaches them: a ray that may soon stop should not walk
    /// the rest of a long run of kept blocks first (an opaque surface's rays did, through
    /// twenty blocks each, to stop in the first few).
    ///
    /// Written for a short dependency chain from block to block (the walk is serial): the
    /// faces are exact float integers stepped by whole blocks, the nearest face is found by
    /// conditional moves, and the branches taken per block are the predictable ones.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn runs_in(
        &self,
        mm: &MinMaxGrid,
        span: &Span,
        walk: &Walk,
        (j0, j1): (i64, i64),
        level: Level,
        keep: &impl Fn(BlockRef) -> bool,
        mut horizon: i64,
        visit: &mut impl FnMut(i64, i64) -> ControlFlow<(), i64>,
    ) -> ControlFlow<(), i64> {
        let min_run = match level {
            Level::Fine => MIN_RUN,
            Level::Coarse => i64::MAX,
        };
        let sh = mm.shift;
        let side = (1i32 << sh) as f32;
        let c = self.sampler.cell(span.pos(j0));
        let mut b = [c[0] >> sh, c[1] >> sh, c[2] >> sh];
        // Per axis: the coordinate of the face ahead (an integer, exact in f32), what a block
        // step adds to it and to `b`, and the block whose face ahead is the grid's (none).
        let mut ahead = [0f32; 3];
        let mut db = [0isize; 3];
        let mut dface = [0f32; 3];
        let mut end_block = [usize::MAX; 3];
        let mut tn = [f32::INFINITY; 3];
        for a in 0..3 {
            if walk.forward[a] {
                ahead[a] = ((b[a] as i32 + 1) << sh) as f32;
                (db[a], dface[a], end_block[a]) = (1, side, mm.last[a]);
            } else if span.delta[a] != 0.0 {
                ahead[a] = ((b[a] as i32) << sh) as f32;
                (db[a], dface[a], end_block[a]) = (-1, -side, 0);
            } else {
                continue;
            }
            // As `walk_blocks`: no face ahead from the last block (forward) or the first.
            let at_end = if walk.forward[a] {
                b[a] >= end_block[a]
            } else {
                b[a] == 0
            };
            if !at_end {
                tn[a] = (ahead[a] - walk.start[a]) * walk.inv_delta[a];
            }
        }
        let last = (j1 - 1) as f32;
        let (mut j, mut run, mut t_entry, mut e_entry) = (j0, false, f32::NEG_INFINITY, 0.0);
        let stride = [1, mm.blocks[0], mm.blocks[0] * mm.blocks[1]];
        let mut id = (b[2] * mm.blocks[1] + b[1]) * mm.blocks[0] + b[0];
        loop {
            // The nearest face (the lowest axis among equals), as one-hot flags: the state
            // below is then updated on every axis by selects, in registers, where indexing
            // it by the axis sent it through memory on the walk's dependency chain.
            let m01 = tn[1] < tn[0];
            let t01 = if m01 { tn[1] } else { tn[0] };
            let on2 = tn[2] < t01;
            let t_exit = if on2 { tn[2] } else { t01 };
            let e01 = if m01 { walk.eps[1] } else { walk.eps[0] };
            let e_exit = if on2 { walk.eps[2] } else { e01 };
            let crossing = [!m01 && !on2, m01 && !on2, on2];
            let kept = keep(BlockRef {
                level,
                id,
                range: mm.ranges[id],
            });
            if kept != run {
                if kept {
                    // The skipped blocks before end `eps` short of this block's entry.
                    j = j.max(ceil_to(t_entry - e_entry, j1));
                } else {
                    // The kept run reaches `eps` past its last block's exit.
                    let end = ceil_to(t_entry + e_entry, j1);
                    if end > j {
                        horizon = visit(j, end)?;
                        j = end;
                    }
                }
                run = kept;
            }
            // This block's samples reach the last one: `ceil(x) >= j1` exactly when
            // `x > j1 - 1`.
            let reach = if kept {
                t_exit + e_exit
            } else {
                t_exit - e_exit
            };
            if !t_exit.is_finite() || reach > last {
                break;
            }
            if kept && reach - j as f32 > horizon.max(min_run) as f32 {
                let end = ceil_to(t_exit + e_exit, j1);
                let end = j + (end - j) / RUN_QUANTUM * RUN_QUANTUM;
                if end > j {
                    horizon = visit(j, end)?;
                    j = end;
                }
            }
            (t_entry, e_entry) = (t_exit, e_exit);
            for k in 0..3 {
                let on = crossing[k];
                b[k] = b[k].wrapping_add_signed(if on { db[k] } else { 0 });
                id = id.wrapping_add_signed(if on { db[k] * stride[k] as isize } else { 0 });
                ahead[k] += if on { dface[k] } else { 0.0 };
                let t = if b[k] == end_block[k] {
                    f32::INFINITY
                } else {
                    (ahead[k] - walk.start[k]) * walk.inv_delta[k]
                };
                tn[k] = if on { t } else { tn[k] };
            }
        }
        if run && j1 > j {
            horizon = visit(j, j1)?;
        }
        ControlFlow::Continue(horizon)
    }

    /// The two-level walk of [`Self::walk`] in runs ([`Self::runs_in`]): `visit(j, end)` once
    /// per run of kept fine blocks inside a run of kept coarse blocks (or per piece of a run
    /// longer than the visitor's horizon); true when `visit` stopped it.
    #[inline(always)]
    pub(crate) fn walk_runs(
        &self,
        span: &Span,
        keep: impl Fn(BlockRef) -> bool,
        horizon: i64,
        mut visit: impl FnMut(i64, i64) -> ControlFlow<(), i64>,
    ) -> bool {
        let walk = Walk::new(span, self.sampler.offset());
        let mut ahead = horizon;
        let mut inner = |j: i64, end: i64| {
            let flow = self.runs_in(
                self.fine,
                span,
                &walk,
                (j, end),
                Level::Fine,
                &keep,
                ahead,
                &mut visit,
            );
            if let ControlFlow::Continue(h) = flow {
                ahead = h;
            }
            flow
        };
        self.runs_in(
            self.coarse,
            span,
            &walk,
            (span.j0, span.j1),
            Level::Coarse,
            &keep,
            horizon,
            &mut inner,
        )
        .is_break()
    }
}

#[cfg(test)]
mod tests;
