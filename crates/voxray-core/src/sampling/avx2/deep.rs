//! A lit chunk of a `u8` grid deep inside: its values and central differences from the same
//! rows of bytes, read once.

use std::arch::x86_64::*;

use super::*;

/// What a lit chunk's values leave for its central differences on a `u8` grid whose samples
/// all lie a voxel or more inside ([`Sampler::deep_values8`]): the four rows of four bytes
/// (from x = cx - 1) that the values read, which the differences read again, and the cells.
pub(crate) struct DeepRows {
    /// Per axis: the cell corner and the fraction, as [`Sampler::axis8`] gives them.
    cells: [(__m256i, __m256); 3],
    /// Per axis: the position less the offset.
    q: [__m256; 3],
    /// Element index of voxel (cx - 1, cy, cz).
    base: __m256i,
    /// The words at rows (cy + dy, cz + dz): `core[dz][dy]`.
    core: [[__m256i; 2]; 2],
}

/// Byte `K` of each lane's word, as f32.
#[inline]
#[target_feature(enable = "avx2")]
fn byte<const SHIFT: i32>(w: __m256i) -> __m256 {
    _mm256_cvtepi32_ps(_mm256_and_si256(
        _mm256_srli_epi32::<SHIFT>(w),
        _mm256_set1_epi32(0xFF),
    ))
}

impl<T: Voxel> Sampler<'_, T> {
    /// [`Self::trilinear8`] for `u8` grids when every lane lies at least one voxel inside
    /// the grid on every axis (so that all the reads of its central differences stay inside
    /// too, without clamps or checks): the same values, and the rows they read kept for
    /// [`Self::deep_differences8`], which then needs four more gathers instead of sixteen.
    /// `None` (and `out` untouched) otherwise.
    ///
    /// # Safety
    /// AVX2 must be available and [`Sampler::gatherable`] true.
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn deep_values8(
        &self,
        a: [f32; 3],
        delta: [f32; 3],
        j0: i64,
        last: i64,
        out: &mut [f32; LANES],
    ) -> Option<DeepRows> {
        if T::KIND != VoxelKind::U8 {
            return None;
        }
        let p = positions(a, delta, j0, last);
        let q = [0, 1, 2].map(|k| _mm256_sub_ps(p[k], _mm256_set1_ps(self.offset[k])));
        // 1 <= q < n - 2 on every axis: the cells' corners c satisfy 1 <= c <= n - 3, so the
        // reads at c - 1 ..= c + 2 lie inside the grid, and the clamps of `axis8` do nothing.
        let mut deep = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
        for k in 0..3 {
            let ge = _mm256_cmp_ps::<_CMP_GE_OQ>(q[k], _mm256_set1_ps(1.0));
            let lt = _mm256_cmp_ps::<_CMP_LT_OQ>(q[k], _mm256_set1_ps(self.hi[k] - 1.0));
            deep = _mm256_and_ps(deep, _mm256_and_ps(ge, lt));
        }
        if _mm256_movemask_ps(deep) != 0xFF {
            return None;
        }
        let cells = [0, 1, 2].map(|k| self.axis8::<true>(k, p[k]));
        let one = _mm256_set1_epi32(1);
        let base = self.index8([_mm256_sub_epi32(cells[0].0, one), cells[1].0, cells[2].0]);
        let (sy, sz) = (self.stride[1] as i32, self.stride[2] as i32);
        let ptr = self.data.as_ptr() as *const i32;
        // SAFETY: every lane's row (cy + dy, cz + dz), dy, dz in 0..2, holds x = cx - 1 ..=
        // cx + 2 inside the grid (checked just now), and those are the four bytes read.
        let row = |o: i32| unsafe {
            _mm256_i32gather_epi32::<1>(ptr, _mm256_add_epi32(base, _mm256_set1_epi32(o)))
        };
        let core = [[row(0), row(sy)], [row(sz), row(sy + sz)]];
        // The corners' values, as `trilinear_lanes` takes them: bytes 1 and 2 are cx, cx + 1.
        let fx = cells[0].1;
        let x = |w: __m256i| lerp(byte::<8>(w), byte::<16>(w), fx);
        let (x00, x10) = (x(core[0][0]), x(core[0][1]));
        let (x01, x11) = (x(core[1][0]), x(core[1][1]));
        let (fy, fz) = (cells[1].1, cells[2].1);
        let v = lerp(lerp(x00, x10, fy), lerp(x01, x11, fy), fz);
        // SAFETY: `out` holds eight f32.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), v) };
        Some(DeepRows {
            cells,
            q,
            base,
            core,
        })
    }

    /// [`Self::central_difference8`] of the chunk that [`Self::deep_values8`] left `rows`
    /// from: every lane, equal to [`Sampler::central_difference`] to the bit. Each y and z line
    /// of three voxels takes two rows of the values and one more: a lane's lines start one
    /// voxel below its cell or at it (`floor(q - 1/2)`), so the extra row lies below or above
    /// the values' two, and each lane's gather reads its own.
    ///
    /// # Safety
    /// As for [`Self::deep_values8`], on whose output it runs.
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn deep_differences8(&self, rows: &DeepRows, out: &mut [[f32; LANES]; 3]) {
        let (sy, sz) = (self.stride[1] as i32, self.stride[2] as i32);
        let ptr = self.data.as_ptr() as *const i32;
        // SAFETY: rows cy - 1 ..= cy + 2 and cz - 1 ..= cz + 2 with x = cx - 1 ..= cx + 2 lie
        // inside the grid for every lane (`deep_values8` checked it).
        let row = |o: __m256i| unsafe {
            _mm256_i32gather_epi32::<1>(ptr, _mm256_add_epi32(rows.base, o))
        };
        let c = rows.core;
        let [(cx, fx), (cy, fy), (cz, fz)] = rows.cells;
        // Per axis, where the lines start (`lo`'s cell, as `central_difference8` takes it)
        // and the fraction beyond.
        let start = |k: usize| {
            let lo = _mm256_sub_ps(rows.q[k], _mm256_set1_ps(0.5));
            let c = _mm256_cvttps_epi32(lo);
            (c, _mm256_sub_ps(lo, _mm256_cvtepi32_ps(c)))
        };
        let line = |v0: __m256, v1: __m256, v2: __m256, t: __m256| {
            lerp(_mm256_sub_ps(v1, v0), _mm256_sub_ps(v2, v1), t)
        };
        let one = _mm256_set1_epi32(1);
        // x: the word from cx - 1 holds the line from either start; shift it to the start.
        let (c0, t0) = start(0);
        let shift = _mm256_slli_epi32::<3>(_mm256_sub_epi32(c0, _mm256_sub_epi32(cx, one)));
        let gx = |w: __m256i| {
            let w = _mm256_srlv_epi32(w, shift);
            line(byte::<0>(w), byte::<8>(w), byte::<16>(w), t0)
        };
        let (d00, d10, d01, d11) = (gx(c[0][0]), gx(c[0][1]), gx(c[1][0]), gx(c[1][1]));
        let g0 = lerp(lerp(d00, d10, fy), lerp(d01, d11, fy), fz);
        // y: a lane's three rows at each z are its two rows of the values and one more, below
        // them (row cy - 1) when its line starts below its cell, else above (cy + 2): one
        // gather a lane picks the row of, not two and a blend.
        let (c1, t1) = start(1);
        let below_y = _mm256_cmpeq_epi32(c1, _mm256_sub_epi32(cy, one));
        let pick = |hi: __m256i, lo: __m256i, below: __m256i| _mm256_blendv_epi8(hi, lo, below);
        let beyond_y = pick(_mm256_set1_epi32(2 * sy), _mm256_set1_epi32(-sy), below_y);
        let gy = |extra: __m256i, r0: __m256i, r1: __m256i| {
            let w = [
                pick(r0, extra, below_y),
                pick(r1, r0, below_y),
                pick(extra, r1, below_y),
            ];
            (
                line(byte::<8>(w[0]), byte::<8>(w[1]), byte::<8>(w[2]), t1),
                line(byte::<16>(w[0]), byte::<16>(w[1]), byte::<16>(w[2]), t1),
            )
        };
        let at_z1 = _mm256_set1_epi32(sz);
        let (e00, e01) = gy(row(beyond_y), c[0][0], c[0][1]);
        let (e10, e11) = gy(row(_mm256_add_epi32(beyond_y, at_z1)), c[1][0], c[1][1]);
        // u = z, v = x.
        let g1 = lerp(lerp(e00, e10, fz), lerp(e01, e11, fz), fx);
        // z: likewise, slice cz - 1 or cz + 2 at each y.
        let (c2, t2) = start(2);
        let below_z = _mm256_cmpeq_epi32(c2, _mm256_sub_epi32(cz, one));
        let beyond_z = pick(_mm256_set1_epi32(2 * sz), _mm256_set1_epi32(-sz), below_z);
        let gz = |extra: __m256i, r0: __m256i, r1: __m256i| {
            let w = [
                pick(r0, extra, below_z),
                pick(r1, r0, below_z),
                pick(extra, r1, below_z),
            ];
            (
                line(byte::<8>(w[0]), byte::<8>(w[1]), byte::<8>(w[2]), t2),
                line(byte::<16>(w[0]), byte::<16>(w[1]), byte::<16>(w[2]), t2),
            )
        };
        let at_y1 = _mm256_set1_epi32(sy);
        let (f00, f10) = gz(row(beyond_z), c[0][0], c[1][0]);
        let (f01, f11) = gz(row(_mm256_add_epi32(beyond_z, at_y1)), c[0][1], c[1][1]);
        // u = x, v = y.
        let g2 = lerp(lerp(f00, f10, fx), lerp(f01, f11, fx), fy);
        for (k, g) in [g0, g1, g2].into_iter().enumerate() {
            // SAFETY: `out[k]` holds eight f32.
            unsafe { _mm256_storeu_ps(out[k].as_mut_ptr(), g) };
        }
    }
}
