//! Central differences of eight samples at once: near a face as the difference of two
//! trilinear values half a voxel apart, in the interior sharing the rows both samples read,
//! each as [`Sampler::central_difference`] computes it.

use std::arch::x86_64::*;

use super::*;

impl<T: Voxel> Sampler<'_, T> {
    /// The form [`Sampler::central_difference`] takes near a face, on the samples of
    /// [`Self::trilinear8`]: per axis, the trilinear value half a voxel beyond minus half a
    /// voxel before, equal to the scalar method lane by lane wherever a lane is not interior;
    /// `false` (and `out` untouched) when a read would come too close to the end of the data.
    ///
    /// # Safety
    /// As for [`Self::trilinear8`].
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn central_difference_apart8(
        &self,
        a: [f32; 3],
        delta: [f32; 3],
        j0: i64,
        last: i64,
        out: &mut [[f32; LANES]; 3],
    ) -> bool {
        let p = positions(a, delta, j0, last);
        let half = _mm256_set1_ps(0.5);
        let mut diff = [[0f32; LANES]; 3];
        for (k, d) in diff.iter_mut().enumerate() {
            let (mut lo, mut hi) = (p, p);
            lo[k] = _mm256_sub_ps(p[k], half);
            hi[k] = _mm256_add_ps(p[k], half);
            let (mut below, mut above) = ([0f32; LANES], [0f32; LANES]);
            // SAFETY: the caller's contract is this function's.
            if !unsafe {
                self.trilinear_lanes(hi, &mut above) && self.trilinear_lanes(lo, &mut below)
            } {
                return false;
            }
            for lane in 0..LANES {
                d[lane] = above[lane] - below[lane];
            }
        }
        *out = diff;
        true
    }

    /// [`Sampler::central_difference`] of the same samples as [`Self::trilinear8`], per axis
    /// (`out[axis][lane]`), for the lanes that lie in the interior where the scalar method
    /// shares reads between the two samples of an axis: returns the mask of lanes written
    /// (bit `lane`), 0 when none is interior or the reads would come near the end of the
    /// data. The caller takes the other lanes one by one.
    ///
    /// # Safety
    /// As for [`Self::trilinear8`].
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn central_difference8(
        &self,
        a: [f32; 3],
        delta: [f32; 3],
        j0: i64,
        last: i64,
        out: &mut [[f32; LANES]; 3],
    ) -> u32 {
        let p = positions(a, delta, j0, last);
        let q = [0, 1, 2].map(|k| _mm256_sub_ps(p[k], _mm256_set1_ps(self.offset[k])));
        let mut interior = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
        for k in 0..3 {
            let ge = _mm256_cmp_ps::<_CMP_GE_OQ>(q[k], _mm256_set1_ps(0.5));
            let lt = _mm256_cmp_ps::<_CMP_LT_OQ>(q[k], _mm256_set1_ps(self.hi[k] - 0.5));
            interior = _mm256_and_ps(interior, _mm256_and_ps(ge, lt));
        }
        let lanes = _mm256_movemask_ps(interior) as u32;
        if lanes == 0 {
            return 0;
        }
        // The other lanes take the grid's middle (interior: some lane is, so every axis is at
        // least two voxels long), which keeps their reads inside; their results are dropped.
        let p = [0, 1, 2].map(|k| {
            let mid = _mm256_set1_ps(self.offset[k] + self.hi[k] / 2.0);
            _mm256_blendv_ps(mid, p[k], interior)
        });
        let q = [0, 1, 2].map(|k| _mm256_sub_ps(p[k], _mm256_set1_ps(self.offset[k])));
        let cells = [0, 1, 2].map(|k| self.axis8::<true>(k, p[k]));
        let mut top = _mm256_setzero_si256();
        let mut lines = [(_mm256_setzero_si256(), _mm256_setzero_ps()); 3];
        for (k, line) in lines.iter_mut().enumerate() {
            let (u, v) = ((k + 1) % 3, (k + 2) % 3);
            let lo = _mm256_sub_ps(q[k], _mm256_set1_ps(0.5));
            let c = _mm256_cvttps_epi32(lo);
            let t = _mm256_sub_ps(lo, _mm256_cvtepi32_ps(c));
            let mut corner = [c; 3];
            corner[u] = cells[u].0;
            corner[v] = cells[v].0;
            let base = self.index8(corner);
            let reach = 2 * self.stride[k] + self.next[u] + self.next[v];
            top = _mm256_max_epi32(top, _mm256_add_epi32(base, _mm256_set1_epi32(reach as i32)));
            *line = (base, t);
        }
        if refuse(top, self.data.len(), T::KIND) {
            return 0;
        }
        let adjacent = self.next[0] == 1;
        for (k, &(base, t)) in lines.iter().enumerate() {
            let (u, v) = ((k + 1) % 3, (k + 2) % 3);
            let (sa, nu, nv) = (
                self.stride[k] as i32,
                self.next[u] as i32,
                self.next[v] as i32,
            );
            let off = |o: i32| _mm256_add_epi32(base, _mm256_set1_epi32(o));
            // SAFETY (all reads below): every read is `base + o` with `o <= 2 sa + nu + nv`
            // plus the gather's overread, checked above; the pair and triple loads read no
            // further than the single loads they replace, plus that overread.
            let at = |o: i32| unsafe { load(self.data, off(o)) };
            let diff = |b: i32| {
                let (v0, v1, v2) = (at(b), at(b + sa), at(b + 2 * sa));
                lerp(_mm256_sub_ps(v1, v0), _mm256_sub_ps(v2, v1), t)
            };
            // The differences at `b` and at its x neighbour `b + 1`, from pairs.
            let diff_pair = |b: i32| {
                let pair = |o: i32| unsafe { load_pair(self.data, off(o)) };
                let ((a0, b0), (a1, b1), (a2, b2)) = (pair(b), pair(b + sa), pair(b + 2 * sa));
                (
                    lerp(_mm256_sub_ps(a1, a0), _mm256_sub_ps(a2, a1), t),
                    lerp(_mm256_sub_ps(b1, b0), _mm256_sub_ps(b2, b1), t),
                )
            };
            let ((d00, d10), (d01, d11)) = match (adjacent, k) {
                (true, 0) => {
                    // Along x the three reads of a line are adjacent.
                    let line = |b: i32| {
                        let (v0, v1, v2) = unsafe { load_triple(self.data, off(b)) };
                        lerp(_mm256_sub_ps(v1, v0), _mm256_sub_ps(v2, v1), t)
                    };
                    ((line(0), line(nu)), (line(nv), line(nu + nv)))
                }
                (true, 1) => {
                    // v is x: the lines at 0 and nv (and nu, nu + nv) are neighbours.
                    let ((d00, d01), (d10, d11)) = (diff_pair(0), diff_pair(nu));
                    ((d00, d10), (d01, d11))
                }
                (true, _) => {
                    // u is x: the lines at 0 and nu (and nv, nu + nv) are neighbours.
                    (diff_pair(0), diff_pair(nv))
                }
                (false, _) => ((diff(0), diff(nu)), (diff(nv), diff(nu + nv))),
            };
            let (fu, fv) = (cells[u].1, cells[v].1);
            let d = lerp(lerp(d00, d10, fu), lerp(d01, d11, fu), fv);
            // SAFETY: `out[k]` holds eight f32.
            unsafe { _mm256_storeu_ps(out[k].as_mut_ptr(), d) };
        }
        lanes
    }
}
