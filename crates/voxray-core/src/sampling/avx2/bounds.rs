//! Which of eight samples' cells can beat the running extreme (MIP and MinIP), from the
//! cells' corner bounds.

use std::arch::x86_64::*;

use super::*;

impl<T: Voxel> Sampler<'_, T> {
    /// For MIP (`MAX`) and MinIP: the lanes, of samples `j0 .. j0 + m` (`m <= 8`), whose cell
    /// bound can beat `best`: strictly, or by a tie at a sample before `best_j`. `bounds` holds
    /// one value per cell (the extreme of its eight corners), `dims` cells per axis, x fastest,
    /// indexed by the cells [`Sampler::locate`] finds. `None` when a gather would read too
    /// close to the end of `bounds`.
    ///
    /// The mask is taken against the holder at the start of the chunk; the holder only gets
    /// better along the chunk, so the lanes a sample-by-sample scan would test are among those
    /// returned.
    ///
    /// # Safety
    /// As for [`Self::trilinear8`]; `bounds.len()` must be below `i32::MAX / 4`.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn beyond8<const MAX: bool>(
        &self,
        bounds: &[T],
        dims: [usize; 3],
        (a, delta): ([f32; 3], [f32; 3]),
        j0: i64,
        m: usize,
        best: f32,
        best_j: i64,
    ) -> Option<u32> {
        debug_assert!((1..=LANES).contains(&m) && bounds.len() < i32::MAX as usize / 4);
        let p = positions(a, delta, j0, j0 + m as i64 - 1);
        let c = [0, 1, 2].map(|k| self.axis8::<true>(k, p[k]).0);
        let idx = _mm256_add_epi32(
            _mm256_mullo_epi32(
                _mm256_add_epi32(
                    _mm256_mullo_epi32(c[2], _mm256_set1_epi32(dims[1] as i32)),
                    c[1],
                ),
                _mm256_set1_epi32(dims[0] as i32),
            ),
            c[0],
        );
        if refuse(idx, bounds.len(), T::KIND) {
            return None;
        }
        // SAFETY: the cells are clamped into the grid of `dims` cells, and `refuse` checked
        // the gather's overread against the length.
        let bound = unsafe { load(bounds, idx) };
        let b = _mm256_set1_ps(best);
        let strict = if MAX {
            _mm256_cmp_ps::<_CMP_GT_OQ>(bound, b)
        } else {
            _mm256_cmp_ps::<_CMP_LT_OQ>(bound, b)
        };
        let tie = _mm256_cmp_ps::<_CMP_EQ_OQ>(bound, b);
        let earlier = (best_j - j0).clamp(0, LANES as i64) as u32;
        let tie_lanes = (1u32 << earlier) - 1;
        let mask = _mm256_movemask_ps(strict) as u32 | (_mm256_movemask_ps(tie) as u32 & tie_lanes);
        Some(mask & ((1u32 << m) - 1))
    }
}
