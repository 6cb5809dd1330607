//! Eight samples of one ray at once, with AVX2 gathers: the trilinear value and the central
//! differences of [`Sampler`], computed lane by lane with the same operations in the same order
//! as the scalar methods (no fused multiply-adds), so a vector sample equals the scalar one to
//! the bit and the picture does not depend on which path took a sample.
//!
//! A gather reads four bytes at each voxel's address, so the last few voxels of the data would
//! read past its end: a chunk whose reads come that close is refused (the caller samples it one
//! by one), which happens only in the last row of the last slice.

use std::arch::x86_64::*;

use super::Sampler;
use crate::volume::{Voxel, VoxelKind};

/// Samples per chunk.
pub(crate) const LANES: usize = 8;

/// Elements a four-byte gather at an element's address reads beyond it.
const fn overread(kind: VoxelKind) -> usize {
    match kind {
        VoxelKind::U8 => 3,
        VoxelKind::U16 | VoxelKind::I16 => 1,
        VoxelKind::F32 => 0,
    }
}

impl<T: Voxel> Sampler<'_, T> {
    /// Whether the vector kernels can index this grid: element offsets, and the largest
    /// offset plus two strides, must fit an `i32` lane.
    pub(super) fn gatherable(&self) -> bool {
        self.data.len() < (i32::MAX as usize) / 4
    }
}

/// The gathered elements at `idx` (element indices) as `f32`.
///
/// # Safety
/// AVX2 must be available, and for every lane `idx + overread(T::KIND) < data.len()`.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn load<T: Voxel>(data: &[T], idx: __m256i) -> __m256 {
    debug_assert!(data.len() < i32::MAX as usize / 4);
    let p = data.as_ptr();
    // SAFETY: the caller keeps every lane's four-byte read inside `data` (see `refuse`).
    unsafe {
        match T::KIND {
            VoxelKind::U8 => {
                let w = _mm256_i32gather_epi32::<1>(p as *const i32, idx);
                _mm256_cvtepi32_ps(_mm256_and_si256(w, _mm256_set1_epi32(0xFF)))
            }
            VoxelKind::U16 => {
                let w = _mm256_i32gather_epi32::<2>(p as *const i32, idx);
                _mm256_cvtepi32_ps(_mm256_and_si256(w, _mm256_set1_epi32(0xFFFF)))
            }
            VoxelKind::I16 => {
                let w = _mm256_i32gather_epi32::<2>(p as *const i32, idx);
                _mm256_cvtepi32_ps(_mm256_srai_epi32::<16>(_mm256_slli_epi32::<16>(w)))
            }
            VoxelKind::F32 => _mm256_i32gather_ps::<4>(p as *const f32, idx),
        }
    }
}

/// The gathered elements at `idx` and at `idx + 1` as `f32`: one gather for the two voxels of
/// an x pair (two for `f32`).
///
/// # Safety
/// AVX2 must be available, and for every lane `idx + max(1, overread(T::KIND)) < data.len()`.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn load_pair<T: Voxel>(data: &[T], idx: __m256i) -> (__m256, __m256) {
    let p = data.as_ptr();
    // SAFETY: the caller keeps every lane's four-byte read, and the next element, inside
    // `data`.
    unsafe {
        match T::KIND {
            VoxelKind::U8 => {
                let w = _mm256_i32gather_epi32::<1>(p as *const i32, idx);
                let byte = _mm256_set1_epi32(0xFF);
                (
                    _mm256_cvtepi32_ps(_mm256_and_si256(w, byte)),
                    _mm256_cvtepi32_ps(_mm256_and_si256(_mm256_srli_epi32::<8>(w), byte)),
                )
            }
            VoxelKind::U16 => {
                let w = _mm256_i32gather_epi32::<2>(p as *const i32, idx);
                (
                    _mm256_cvtepi32_ps(_mm256_and_si256(w, _mm256_set1_epi32(0xFFFF))),
                    _mm256_cvtepi32_ps(_mm256_srli_epi32::<16>(w)),
                )
            }
            VoxelKind::I16 => {
                let w = _mm256_i32gather_epi32::<2>(p as *const i32, idx);
                (
                    _mm256_cvtepi32_ps(_mm256_srai_epi32::<16>(_mm256_slli_epi32::<16>(w))),
                    _mm256_cvtepi32_ps(_mm256_srai_epi32::<16>(w)),
                )
            }
            VoxelKind::F32 => (
                _mm256_i32gather_ps::<4>(p as *const f32, idx),
                _mm256_i32gather_ps::<4>(p.add(1) as *const f32, idx),
            ),
        }
    }
}

/// The gathered elements at `idx`, `idx + 1` and `idx + 2` as `f32` (one gather for `u8`).
///
/// # Safety
/// AVX2 must be available, and for every lane `idx + 2 + overread(T::KIND) < data.len()`.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn load_triple<T: Voxel>(data: &[T], idx: __m256i) -> (__m256, __m256, __m256) {
    // SAFETY: the caller's bound covers every read below: the u8 gather reads `idx .. idx + 3`,
    // the pair `idx .. idx + 1` and the last load `idx + 2` plus its overread.
    unsafe {
        if T::KIND == VoxelKind::U8 {
            let w = _mm256_i32gather_epi32::<1>(data.as_ptr() as *const i32, idx);
            let byte = _mm256_set1_epi32(0xFF);
            let b = |w: __m256i| _mm256_cvtepi32_ps(_mm256_and_si256(w, byte));
            return (
                b(w),
                b(_mm256_srli_epi32::<8>(w)),
                b(_mm256_srli_epi32::<16>(w)),
            );
        }
        let (v0, v1) = load_pair(data, idx);
        (
            v0,
            v1,
            load(data, _mm256_add_epi32(idx, _mm256_set1_epi32(2))),
        )
    }
}

/// True when some lane of `top` (the largest element index a lane will read) would make a
/// gather read past the end of `len` elements.
#[inline]
#[target_feature(enable = "avx2")]
fn refuse(top: __m256i, len: usize, kind: VoxelKind) -> bool {
    let m = _mm256_max_epi32(top, _mm256_permute2x128_si256::<1>(top, top));
    let m = _mm256_max_epi32(m, _mm256_shuffle_epi32::<0b0100_1110>(m));
    let m = _mm256_max_epi32(m, _mm256_shuffle_epi32::<0b1011_0001>(m));
    let top = _mm256_cvtsi256_si32(m);
    top < 0 || top as usize + overread(kind) >= len
}

/// [`crate::sampling::lerp`] on eight lanes, by the same operations.
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) fn lerp(a: __m256, b: __m256, t: __m256) -> __m256 {
    _mm256_add_ps(a, _mm256_mul_ps(_mm256_sub_ps(b, a), t))
}

/// Positions of samples `j0 .. j0 + 8` at `a + j * delta` (lanes past `last` take `last`).
#[inline]
#[target_feature(enable = "avx2")]
fn positions(a: [f32; 3], delta: [f32; 3], j0: i64, last: i64) -> [__m256; 3] {
    let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let j = _mm256_add_epi32(_mm256_set1_epi32(j0 as i32), lanes);
    let j = _mm256_cvtepi32_ps(_mm256_min_epi32(j, _mm256_set1_epi32(last as i32)));
    [0, 1, 2].map(|k| {
        _mm256_add_ps(
            _mm256_set1_ps(a[k]),
            _mm256_mul_ps(j, _mm256_set1_ps(delta[k])),
        )
    })
}

impl<T: Voxel> Sampler<'_, T> {
    /// [`Sampler::axis`] on eight lanes: the cell corner and the fraction along axis `a`;
    /// without `CLAMP`, for positions known to lie a voxel or more inside, where the clamps
    /// change nothing (the same lanes to the bit, fewer operations).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn axis8<const CLAMP: bool>(&self, a: usize, x: __m256) -> (__m256i, __m256) {
        let q = _mm256_sub_ps(x, _mm256_set1_ps(self.offset[a]));
        if !CLAMP {
            let c = _mm256_cvttps_epi32(q);
            return (c, _mm256_sub_ps(q, _mm256_cvtepi32_ps(c)));
        }
        // maxps/minps return the second operand unless the comparison holds: exactly
        // `if q > 0 { q } else { 0 }` (a NaN lands on 0) and `if q < hi { q } else { hi }`.
        let q = _mm256_max_ps(q, _mm256_setzero_ps());
        let q = _mm256_min_ps(q, _mm256_set1_ps(self.hi[a]));
        let c = _mm256_cvttps_epi32(q);
        let c = _mm256_min_epi32(c, _mm256_set1_epi32(self.max_cell_i[a] as i32));
        (c, _mm256_sub_ps(q, _mm256_cvtepi32_ps(c)))
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn index8(&self, c: [__m256i; 3]) -> __m256i {
        let sy = _mm256_set1_epi32(self.stride[1] as i32);
        let sz = _mm256_set1_epi32(self.stride[2] as i32);
        _mm256_add_epi32(
            _mm256_add_epi32(c[0], _mm256_mullo_epi32(c[1], sy)),
            _mm256_mullo_epi32(c[2], sz),
        )
    }

    /// Trilinear values of samples `j0 .. j0 + 8` of the ray `a + j * delta` (lanes past
    /// `last` repeat sample `last`) into `out`, equal to [`Sampler::trilinear`] lane by lane;
    /// `false` (and `out` untouched) when the chunk reads too close to the end of the data.
    ///
    /// # Safety
    /// AVX2 must be available ([`crate::cpu::has_avx2`]) and [`Sampler::gatherable`] true.
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn trilinear8(
        &self,
        a: [f32; 3],
        delta: [f32; 3],
        j0: i64,
        last: i64,
        out: &mut [f32; LANES],
    ) -> bool {
        let p = positions(a, delta, j0, last);
        // SAFETY: the caller's contract is this function's.
        unsafe { self.trilinear_lanes(p, out) }
    }

    /// Whether every position `p` with `1 + margin <= p - offset < n - 2 - margin` on every
    /// axis holds at both given points: then, the box being convex, every sample between them
    /// (rounded by at most `margin`) lies a voxel or more inside, where [`Self::trilinear8_inside`]
    /// may take it.
    pub(crate) fn segment_inside(&self, ends: [[f32; 3]; 2], margin: f32) -> bool {
        ends.iter().all(|p| {
            (0..3).all(|k| {
                let q = p[k] - self.offset[k];
                q >= 1.0 + margin && q < self.hi[k] - 1.0 - margin
            })
        })
    }

    /// [`Self::trilinear8`] for samples that all lie a voxel or more inside the grid
    /// ([`Self::segment_inside`]): the clamps change nothing there and every read stays inside,
    /// so neither is done; the same values to the bit.
    ///
    /// # Safety
    /// As for [`Self::trilinear8`], and every lane's position (sample `j0 + lane`, or `last`)
    /// must lie inside as [`Self::segment_inside`] says.
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn trilinear8_inside(
        &self,
        a: [f32; 3],
        delta: [f32; 3],
        j0: i64,
        last: i64,
        out: &mut [f32; LANES],
    ) {
        let p = positions(a, delta, j0, last);
        // Without the clamps, which hold no lane here: 1 <= q < n - 2.
        let [(cx, fx), (cy, fy), (cz, fz)] = [0, 1, 2].map(|k| self.axis8::<false>(k, p[k]));
        let base = self.index8([cx, cy, cz]);
        // SAFETY: corners c <= n - 3 on every axis, so each read (a corner plus `next`, plus
        // a gather's overread of at most three elements along x) lies inside the grid.
        let v = unsafe { self.blend8(base, [fx, fy, fz]) };
        // SAFETY: `out` holds eight f32.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), v) };
    }

    /// Trilinear values at eight given positions (`p[axis][lane]`), equal to
    /// [`Sampler::trilinear`] lane by lane; `false` (and `out` untouched) when a read would
    /// come too close to the end of the data.
    ///
    /// # Safety
    /// As for [`Self::trilinear8`].
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn trilinear_at8(
        &self,
        p: &[[f32; LANES]; 3],
        out: &mut [f32; LANES],
    ) -> bool {
        // SAFETY: each row holds eight f32.
        let p = p.each_ref().map(|x| unsafe { _mm256_loadu_ps(x.as_ptr()) });
        // SAFETY: the caller's contract is this function's.
        unsafe { self.trilinear_lanes(p, out) }
    }

    /// # Safety
    /// As for [`Self::trilinear8`].
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn trilinear_lanes(&self, p: [__m256; 3], out: &mut [f32; LANES]) -> bool {
        let [(cx, fx), (cy, fy), (cz, fz)] = [0, 1, 2].map(|k| self.axis8::<true>(k, p[k]));
        let base = self.index8([cx, cy, cz]);
        let [nx, ny, nz] = self.next.map(|n| n as i32);
        if refuse(
            _mm256_add_epi32(base, _mm256_set1_epi32(nx + ny + nz)),
            self.data.len(),
            T::KIND,
        ) {
            return false;
        }
        // SAFETY: every read is `base + o` with `o <= nx + ny + nz`, and `refuse` checked
        // that this plus the gather's overread stays below the length.
        let v = unsafe { self.blend8(base, [fx, fy, fz]) };
        // SAFETY: `out` holds eight f32.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), v) };
        true
    }

    /// The trilinear blend of the eight corners from element `base` (the lower corner of
    /// each lane's cell) with fractions `f` per axis, as [`Sampler::trilinear`] takes it.
    ///
    /// # Safety
    /// AVX2 must be available, and every read, `base + o` with `o <= nx + ny + nz` plus the
    /// gather's overread, must lie inside the data.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn blend8(&self, base: __m256i, [fx, fy, fz]: [__m256; 3]) -> __m256 {
        let [nx, ny, nz] = self.next.map(|n| n as i32);
        // SAFETY (every read below): the caller's contract.
        let at = |o: i32| unsafe { load(self.data, _mm256_add_epi32(base, _mm256_set1_epi32(o))) };
        if nx == 1 {
            // The x neighbours are adjacent: one gather per pair. The reads end at
            // `base + ny + nz + 1 + overread`, within the caller's bound.
            // SAFETY: as for `at`.
            let pair = |o: i32| unsafe {
                load_pair(self.data, _mm256_add_epi32(base, _mm256_set1_epi32(o)))
            };
            let ((v000, v100), (v010, v110)) = (pair(0), pair(ny));
            let ((v001, v101), (v011, v111)) = (pair(nz), pair(ny + nz));
            let x00 = lerp(v000, v100, fx);
            let x10 = lerp(v010, v110, fx);
            let x01 = lerp(v001, v101, fx);
            let x11 = lerp(v011, v111, fx);
            lerp(lerp(x00, x10, fy), lerp(x01, x11, fy), fz)
        } else {
            let x00 = lerp(at(0), at(nx), fx);
            let x10 = lerp(at(ny), at(nx + ny), fx);
            let x01 = lerp(at(nz), at(nx + nz), fx);
            let x11 = lerp(at(ny + nz), at(nx + ny + nz), fx);
            lerp(lerp(x00, x10, fy), lerp(x01, x11, fy), fz)
        }
    }
}

mod bounds;
mod deep;
mod gradient;
#[cfg(test)]
mod tests;

pub(crate) use deep::DeepRows;
