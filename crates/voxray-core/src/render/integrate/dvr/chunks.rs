//! The DVR interior in chunks of eight samples through the AVX2 kernels: the values of a
//! batch of chunks first, then (lit) their gradients, then lighting and compositing, so that
//! each stage's gathers overlap. The sums of the scalar compositing lane by lane, associated as
//! a scan, so within a few ulps of it.

use crate::render::integrate::dvr::lanes as vector;
use crate::render::integrate::dvr::{Accum, DvrRay, Tables};
use crate::render::span::Span;
use crate::sampling::avx2;
use crate::volume::Voxel;

/// Chunks of eight samples whose values (and gradients) are taken before their colours, so
/// that the chunks' gathers overlap (one chunk at a time leaves each gather's latency
/// exposed; past six, more chunks gain nothing). Rays that may stop soon take fewer (see
/// `interior8_sums`).
const BATCH: usize = 6;

/// What the lit stages of a batch leave for the next (see `DvrRay::interior8_sums`): one
/// per thread, never cleared. A batch writes each entry it reads first (the rows of its
/// `chunks` chunks, the colours and gradients of those it marks live), so nothing of an
/// earlier run or ray is read, and no batch pays for clearing or moving its 4 KB.
struct LitBatch {
    /// Lit chunks deep inside a u8 grid keep the rows their values read, which their central
    /// differences read again.
    deep: [Option<avx2::DeepRows>; BATCH],
    colours: [vector::Rgba8; BATCH],
    grads: [[[f32; avx2::LANES]; 3]; BATCH],
}

impl LitBatch {
    const EMPTY: Self = LitBatch {
        deep: [const { None }; BATCH],
        colours: [[[0.0; avx2::LANES]; 4]; BATCH],
        grads: [[[0.0; avx2::LANES]; 3]; BATCH],
    };
}

thread_local! {
    static LIT_BATCH: std::cell::RefCell<LitBatch> = const { std::cell::RefCell::new(LitBatch::EMPTY) };
}

impl<T: Voxel> DvrRay<'_, '_, '_, T> {
    /// The central differences of interior samples `j .. j + m` (`m <= 8`, none beyond
    /// `last`), per axis (`d[axis][lane]`), through the vector kernels where they reach.
    #[inline]
    fn gradients8(
        &self,
        span: &Span,
        j: i64,
        last: i64,
        m: usize,
        d: &mut [[f32; avx2::LANES]; 3],
    ) {
        let s = self.field.sampler;
        // SAFETY: `vector` is only set where `avx2::available()` and `gatherable()` hold.
        let done = unsafe { s.central_difference8(span.a, span.delta, j, last, d) };
        let all = (1u32 << m) - 1;
        if done & all != all {
            // Lanes near a face take the difference of values half a voxel apart, eight
            // at once (or one by one near the end of the data).
            let mut apart = [[0f32; avx2::LANES]; 3];
            // SAFETY: as above.
            let vector =
                unsafe { s.central_difference_apart8(span.a, span.delta, j, last, &mut apart) };
            for lane in (0..m).filter(|&lane| done & (1 << lane) == 0) {
                let g = if vector {
                    [apart[0][lane], apart[1][lane], apart[2][lane]]
                } else {
                    s.central_difference(span.pos(j + lane as i64))
                };
                for k in 0..3 {
                    d[k][lane] = g[k];
                }
            }
        }
    }

    /// Lay the premultiplied samples `j .. j + m` (`c[channel][lane]`) under what `acc`
    /// holds (its colour partly in `sums`), in order; true when the ray stopped. The sums of
    /// `add` lane by lane, associated as a scan ([`vector::under8`]) and summed per lane
    /// ([`vector::LaneSums`]), so within a few ulps of them; the depth's lane and the stop's
    /// are found on the scan's transmittances, with `add`'s tests.
    #[inline(always)]
    fn composite8(
        &self,
        span: &Span,
        j: i64,
        m: usize,
        c: &vector::Rgba8,
        acc: &mut Accum,
        sums: &mut vector::LaneSums,
    ) -> bool {
        // The opacity only grows along the chunk, so unless it passes one half (for the depth)
        // or the stopping opacity by the chunk's end, the lanes go down without those checks.
        // SAFETY: `vector` (which brought the chunk here) is only set where AVX2 is available.
        let under = unsafe { vector::under8(c, m) };
        let trans = acc.trans * under.through;
        let alpha = 1.0 - trans;
        if alpha < self.dvr.early_stop && (alpha < 0.5 || !acc.depth.is_nan()) {
            // SAFETY: as above.
            unsafe { sums.add(&under, c, acc.trans) };
            acc.trans = trans;
            return false;
        }
        // Where the opacity reaches one half and the stopping opacity, from the scan's
        // transmittances rather than lane by lane through `add`: every ray passes here once
        // or twice.
        // SAFETY: as above.
        let (half, stops) = unsafe { under.reaching(acc.trans, self.dvr.early_stop, m) };
        // A ray that stops takes no lane past its stop (which, for a stopping opacity below
        // one half, may come before the depth's lane).
        let taken = if stops != 0 {
            (2u32 << stops.trailing_zeros()) - 1
        } else {
            u32::MAX
        };
        if acc.depth.is_nan() && half & taken != 0 {
            acc.depth = span.t(j + (half & taken).trailing_zeros() as i64) as f32;
        }
        if stops != 0 {
            let last = stops.trailing_zeros() as usize;
            // SAFETY: as above.
            unsafe {
                sums.add(&under.cut_after(last), c, acc.trans);
                acc.trans = under.trans_after(acc.trans, last);
            }
            acc.done = true;
            return true;
        }
        // SAFETY: as above.
        unsafe { sums.add(&under, c, acc.trans) };
        acc.trans = trans;
        false
    }

    /// Give the end samples among lanes `0..m` of the chunk from sample `jk` (values `v`,
    /// colours `c` from the interior table) their own colours: opacity from the function
    /// itself, corrected for the length each stands for, premultiplied unless lit (the
    /// lighting then multiplies), as [`Self::sample`] has them.
    #[inline(always)]
    fn end_lanes(
        &self,
        tables: &Tables,
        span: &Span,
        jk: i64,
        m: usize,
        v: &[f32; avx2::LANES],
        c: &mut vector::Rgba8,
    ) {
        if jk > 0 && jk + (m as i64) < span.n - 1 {
            return;
        }
        for j in [0, span.n - 1] {
            if j < jk || j >= jk + m as i64 {
                continue;
            }
            let lane = (j - jk) as usize;
            let b = tables.base.lookup(v[lane]);
            let (rgb, a) = if b[3] <= 0.0 {
                ([0.0; 3], 0.0)
            } else {
                let ratio = span.weight(j) / self.dvr.reference_step;
                ([b[0], b[1], b[2]], 1.0 - (1.0 - b[3]).powf(ratio as f32))
            };
            let m = if self.lights.is_some() { 1.0 } else { a };
            for k in 0..3 {
                c[k][lane] = rgb[k] * m;
            }
            c[3][lane] = a;
        }
    }

    /// Interior samples `[j, stop)` in batches of chunks: the values of a batch first, then
    /// (when lit) the gradients of its chunks that are not transparent, then lighting and
    /// compositing. Each stage's gathers for the batch's chunks are independent and overlap;
    /// one chunk's whole work at a time left each gather's memory latency exposed. True when
    /// the ray stopped.
    ///
    /// # Safety
    /// AVX2 must be available (compiled for it, so the chunk kernels inline here).
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn interior8(
        &self,
        tables: &Tables,
        span: &Span,
        j: i64,
        stop: i64,
        acc: &mut Accum,
    ) -> bool {
        let mut sums = vector::LaneSums::new();
        // One call site: with two, `trilinear8_inside` was no longer inlined into it.
        let stopped = LIT_BATCH.with_borrow_mut(|scratch| {
            let lit = self.lights.is_some().then_some(scratch);
            // SAFETY: AVX2 is available (this function's contract).
            unsafe { self.interior8_sums(tables, span, j, stop, acc, &mut sums, lit) }
        });
        let rgb = sums.total();
        for k in 0..3 {
            acc.rgb[k] += rgb[k];
        }
        stopped
    }

    /// [`Self::interior8`], the colour the fast chunks add kept in `sums`; `lit` (given when
    /// the samples are lit) holds the lit stages' outputs.
    ///
    /// # Safety
    /// As for [`Self::interior8`].
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn interior8_sums(
        &self,
        tables: &Tables,
        span: &Span,
        mut j: i64,
        stop: i64,
        acc: &mut Accum,
        sums: &mut vector::LaneSums,
        mut lit: Option<&mut LitBatch>,
    ) -> bool {
        const L: usize = avx2::LANES;
        let last = stop - 1;
        let clear = tables.interior.clear_bounds();
        // A run a voxel or more inside needs no clamps or read checks; nor does a batch of a
        // run that ends near a face (as opaque rays' runs often do, long after they stop).
        let run_inside = self
            .field
            .sampler
            .segment_inside([span.pos(j), span.pos(last)], span.margin);
        // Cleared once per run rather than per batch; a batch writes the values of its
        // `chunks` chunks before reading them.
        let mut values = [[0f32; L]; BATCH];
        while j < stop {
            // A ray that may stop soon takes the values of fewer chunks: those past its stop
            // would be gathered for nothing. Two at least, so that gathers still overlap.
            let cap = if self.stop.batch_through(acc.trans) {
                BATCH
            } else {
                (self.stop.horizon(acc.trans).max(0) as usize / L + 2).min(BATCH)
            };
            let n = ((stop - j) as usize).min(cap * L);
            let chunks = n.div_ceil(L);
            // Every lane of the batch lies between samples `j` and `j + n - 1` (a last chunk
            // cut short repeats sample `last`, which is then `j + n - 1`).
            let inside = run_inside
                || self
                    .field
                    .sampler
                    .segment_inside([span.pos(j), span.pos(j + n as i64 - 1)], span.margin);
            let at = |k: usize| (j + (k * L) as i64, (n - k * L).min(L));
            let s = self.field.sampler;
            for (k, v) in values.iter_mut().enumerate().take(chunks) {
                if let Some(lit) = lit.as_deref_mut() {
                    // SAFETY: `vector` is only set where AVX2 is available and the grid is
                    // gatherable.
                    lit.deep[k] = unsafe { s.deep_values8(span.a, span.delta, at(k).0, last, v) };
                    if lit.deep[k].is_some() {
                        continue;
                    }
                }
                // A batch that reaches a face (or starts at one, with its end sample) has
                // most of its chunks inside all the same: only those that reach it clamp.
                let (jk, m) = at(k);
                if inside
                    || s.segment_inside([span.pos(jk), span.pos(jk + m as i64 - 1)], span.margin)
                {
                    // SAFETY: `vector` is only set where AVX2 is available and the grid is
                    // gatherable; every sample of the chunk lies inside (a short chunk
                    // repeats its last, `jk + m - 1`).
                    unsafe { s.trilinear8_inside(span.a, span.delta, jk, last, v) };
                } else {
                    self.values8(span, at(k).0, last, v);
                }
            }
            debug_assert_eq!(self.lights.is_some(), lit.is_some());
            match (&self.lights, lit.as_deref_mut()) {
                (None, _) | (_, None) => {
                    for (k, v) in values.iter().enumerate().take(chunks) {
                        // A chunk of transparent values adds nothing: no lookup, no scan.
                        // SAFETY: `vector` is only set where AVX2 is available.
                        if unsafe { vector::clear8(v, clear) } {
                            continue;
                        }
                        // SAFETY: as above.
                        let mut c = unsafe { vector::lookup8(&tables.interior, v) };
                        let (jk, m) = at(k);
                        self.end_lanes(tables, span, jk, m, v, &mut c);
                        if self.composite8(span, jk, m, &c, acc, sums) {
                            return true;
                        }
                    }
                }
                (Some(lights), Some(lit)) => {
                    let LitBatch {
                        deep,
                        colours,
                        grads,
                    } = lit;
                    let mut live = [false; BATCH];
                    let gradient = |k: usize, grads: &mut [[f32; L]; 3]| match &deep[k] {
                        // SAFETY: as above, on the rows `deep_values8` left.
                        Some(rows) => unsafe { s.deep_differences8(rows, grads) },
                        None => self.gradients8(span, at(k).0, last, at(k).1, grads),
                    };
                    // Every live chunk of the batch takes its gradient before any is lit, the
                    // gathers overlapping, even those past where the ray stops: taking the
                    // gradients past the horizon one by one, to spare them, leaves each
                    // chunk's lighting waiting on its own gathers; the batch is already cut
                    // short where the ray can stop soon.
                    for k in 0..chunks {
                        // Transparent values: no lookup, no gradient, nothing added.
                        // SAFETY: as above.
                        if unsafe { vector::clear8(&values[k], clear) } {
                            continue;
                        }
                        // SAFETY: as above.
                        colours[k] = unsafe { vector::lookup8(&tables.interior, &values[k]) };
                        let (jk, m) = at(k);
                        self.end_lanes(tables, span, jk, m, &values[k], &mut colours[k]);
                        // Transparent chunks need no gradient (and add nothing).
                        live[k] = colours[k][3].iter().take(at(k).1).any(|&a| a > 0.0);
                        if live[k] {
                            gradient(k, &mut grads[k]);
                        }
                    }
                    for k in (0..chunks).filter(|&k| live[k]) {
                        // SAFETY: as above.
                        unsafe {
                            vector::light8(lights, &self.field.to_world, &grads[k], &mut colours[k])
                        };
                        let (jk, m) = at(k);
                        if self.composite8(span, jk, m, &colours[k], acc, sums) {
                            return true;
                        }
                    }
                }
            }
            j += n as i64;
        }
        false
    }

    /// The trilinear values of interior samples `j .. j + 8` (lanes past `last` repeat it).
    #[inline(always)]
    fn values8(&self, span: &Span, j: i64, last: i64, v: &mut [f32; avx2::LANES]) {
        let s = self.field.sampler;
        // SAFETY: `vector` is only set where `avx2::available()` and `gatherable()` hold.
        if !unsafe { s.trilinear8(span.a, span.delta, j, last, v) } {
            for (lane, x) in v.iter_mut().enumerate() {
                *x = s.trilinear(span.pos((j + lane as i64).min(last)));
            }
        }
    }
}
