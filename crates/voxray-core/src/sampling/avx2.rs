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

#[inline]
#[target_feature(enable = "avx2")]
fn lerp(a: __m256, b: __m256, t: __m256) -> __m256 {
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
    /// [`Sampler::axis`] on eight lanes.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn axis8(&self, a: usize, x: __m256) -> (__m256i, __m256) {
        let q = _mm256_sub_ps(x, _mm256_set1_ps(self.offset[a]));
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
        // `axis8` without its clamps, which hold no lane here: 1 <= q < n - 2.
        let cell = |k: usize| {
            let q = _mm256_sub_ps(p[k], _mm256_set1_ps(self.offset[k]));
            let c = _mm256_cvttps_epi32(q);
            (c, _mm256_sub_ps(q, _mm256_cvtepi32_ps(c)))
        };
        let ((cx, fx), (cy, fy), (cz, fz)) = (cell(0), cell(1), cell(2));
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
        let (cx, fx) = self.axis8(0, p[0]);
        let (cy, fy) = self.axis8(1, p[1]);
        let (cz, fz) = self.axis8(2, p[2]);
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
        let cells = [0, 1, 2].map(|k| self.axis8(k, p[k]));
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
        let cells = [0, 1, 2].map(|k| self.axis8(k, p[k]));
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
        let c = [0, 1, 2].map(|k| self.axis8(k, p[k]).0);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::Grid;

    fn rnd(seed: &mut u64) -> f32 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*seed >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Every lane equals the scalar method to the bit, for each voxel type, on random rays
    /// that run through the faces and the last voxels (where chunks are refused).
    fn lanes_equal_scalar<T: Voxel>(make: impl Fn(u64) -> T) {
        if !crate::cpu::test_can_run("avx2", crate::cpu::has_avx2()) {
            return;
        }
        let dims = [9usize, 7, 6];
        let data: Vec<T> = (0..dims.iter().product::<usize>())
            .map(|i| make(i as u64))
            .collect();
        let g = Grid::new(&data, dims).unwrap();
        let mut seed = 7u64;
        let (mut vec_values, mut vec_diffs, mut partial_diffs, mut face_lanes) = (0, 0, 0, 0);
        let mut inside = 0;
        for offset in [[0usize; 3], [3, 2, 5]] {
            let s = Sampler::with_offset(&g, offset);
            for _ in 0..3000 {
                let a = [0, 1, 2]
                    .map(|k| offset[k] as f32 + rnd(&mut seed) * (dims[k] + 2) as f32 - 1.5);
                let delta = [0, 1, 2].map(|_| (rnd(&mut seed) - 0.5) * 0.8);
                let j0 = (rnd(&mut seed) * 4.0) as i64;
                let last = j0 + (rnd(&mut seed) * 9.0) as i64;
                let mut v = [f32::NAN; LANES];
                let mut d = [[f32::NAN; LANES]; 3];
                // SAFETY: AVX2 was checked above; the grid is tiny.
                let (ok_v, ok_d) = unsafe {
                    (
                        s.trilinear8(a, delta, j0, last, &mut v),
                        s.central_difference8(a, delta, j0, last, &mut d),
                    )
                };
                let ends = [0, 1, 2].map(|k| a[k] + j0 as f32 * delta[k]);
                let ends = [
                    ends,
                    [0, 1, 2].map(|k| a[k] + last.max(j0) as f32 * delta[k]),
                ];
                if s.segment_inside(ends, 1e-4) {
                    let mut w = [f32::NAN; LANES];
                    // SAFETY: as above; every lane lies between the two ends.
                    unsafe { s.trilinear8_inside(a, delta, j0, last.max(j0), &mut w) };
                    for (lane, &got) in w.iter().enumerate() {
                        let j = (j0 + lane as i64).min(last.max(j0)) as f32;
                        let p = [0, 1, 2].map(|k| a[k] + j * delta[k]);
                        assert_eq!(got.to_bits(), s.trilinear(p).to_bits(), "{p:?}");
                    }
                    inside += 1;
                }
                let mut apart = [[f32::NAN; LANES]; 3];
                // SAFETY: as above.
                let ok_apart =
                    unsafe { s.central_difference_apart8(a, delta, j0, last, &mut apart) };
                for lane in 0..LANES {
                    let j = (j0 + lane as i64).min(last) as f32;
                    let p = [0, 1, 2].map(|k| a[k] + j * delta[k]);
                    if ok_v {
                        assert_eq!(v[lane].to_bits(), s.trilinear(p).to_bits(), "{p:?}");
                    }
                    let q = [0, 1, 2].map(|k| p[k] - offset[k] as f32);
                    let interior = (0..3).all(|k| q[k] >= 0.5 && q[k] < (dims[k] - 1) as f32 - 0.5);
                    if ok_apart && !interior {
                        let want = s.central_difference(p);
                        for k in 0..3 {
                            assert_eq!(apart[k][lane].to_bits(), want[k].to_bits(), "{p:?} {k}");
                        }
                        face_lanes += 1;
                    }
                    if ok_d & (1 << lane) != 0 {
                        let want = s.central_difference(p);
                        for k in 0..3 {
                            assert_eq!(d[k][lane].to_bits(), want[k].to_bits(), "{p:?} {k}");
                        }
                    }
                }
                vec_values += ok_v as usize;
                vec_diffs += (ok_d == 0xFF) as usize;
                partial_diffs += (ok_d != 0 && ok_d != 0xFF) as usize;
            }
        }
        // Most chunks take the vector path; some (near the end of the data) are refused,
        // except for f32, whose gathers read nothing beyond the voxel.
        assert!(vec_values > 4000, "{vec_values}");
        assert_eq!(vec_values < 6000, overread(T::KIND) > 0, "{vec_values}");
        assert!(vec_diffs > 100, "{vec_diffs}");
        // Chunks that cross a face keep their interior lanes.
        assert!(partial_diffs > 100, "{partial_diffs}");
        assert!(face_lanes > 1000, "{face_lanes}");
        // Some chunks lie a voxel or more inside and take the clamp-free kernel.
        assert!(inside > 50, "{inside}");
    }

    /// The deep-interior pair gives the values and central differences of the one-sample
    /// methods to the bit, and refuses chunks with a lane too near a face (or not `u8`); so
    /// does the clamp-free trilinear on segments found inside.
    #[test]
    fn deep_values_and_differences_equal_scalar() {
        if !crate::cpu::test_can_run("avx2", crate::cpu::has_avx2()) {
            return;
        }
        let dims = [20usize, 17, 15];
        let data: Vec<u8> = (0..dims.iter().product::<usize>())
            .map(|i| ((i * 37 + 11) % 251) as u8)
            .collect();
        let g = Grid::new(&data, dims).unwrap();
        let mut seed = 23u64;
        let (mut deep, mut refused, mut inside) = (0, 0, 0);
        for offset in [[0usize; 3], [3, 2, 5]] {
            let s = Sampler::with_offset(&g, offset);
            for _ in 0..4000 {
                let a = [0, 1, 2]
                    .map(|k| offset[k] as f32 + 0.5 + rnd(&mut seed) * (dims[k] - 1) as f32);
                let delta = [0, 1, 2].map(|_| (rnd(&mut seed) - 0.5) * 0.5);
                let last = (rnd(&mut seed) * 9.0) as i64;
                let mut v = [f32::NAN; LANES];
                // SAFETY: AVX2 was checked above; the grid is tiny.
                let Some(rows) = (unsafe { s.deep_values8(a, delta, 0, last, &mut v) }) else {
                    refused += 1;
                    continue;
                };
                // A chunk inside by the segment test takes the clamp-free values too.
                let ends = [a, [0, 1, 2].map(|k| a[k] + last as f32 * delta[k])];
                if s.segment_inside(ends, 1e-4) {
                    let mut w = [f32::NAN; LANES];
                    // SAFETY: as above; every lane lies between the two ends.
                    unsafe { s.trilinear8_inside(a, delta, 0, last, &mut w) };
                    assert_eq!(w.map(f32::to_bits), v.map(f32::to_bits));
                    inside += 1;
                }
                let mut d = [[f32::NAN; LANES]; 3];
                // SAFETY: as above, on `deep_values8`'s rows.
                unsafe { s.deep_differences8(&rows, &mut d) };
                deep += 1;
                for lane in 0..LANES {
                    let j = (lane as i64).min(last) as f32;
                    let p = [0, 1, 2].map(|k| a[k] + j * delta[k]);
                    let q = [0, 1, 2].map(|k| p[k] - offset[k] as f32);
                    assert!((0..3).all(|k| q[k] >= 1.0 && q[k] < (dims[k] - 3) as f32 + 1.0));
                    assert_eq!(v[lane].to_bits(), s.trilinear(p).to_bits(), "{p:?}");
                    let want = s.central_difference(p);
                    for k in 0..3 {
                        assert_eq!(d[k][lane].to_bits(), want[k].to_bits(), "{p:?} {k}");
                    }
                }
            }
        }
        assert!(
            deep > 2000 && refused > 500 && inside > 1000,
            "{deep} {refused} {inside}"
        );
        // Other voxel types go the general way.
        let wide: Vec<u16> = data.iter().map(|&x| x as u16).collect();
        let gw = Grid::new(&wide, dims).unwrap();
        let mut v = [0f32; LANES];
        // SAFETY: as above.
        let none = unsafe { Sampler::new(&gw).deep_values8([9.0; 3], [0.1; 3], 0, 7, &mut v) };
        assert!(none.is_none());
    }

    /// The lanes `beyond8` returns are exactly those whose cell bound beats the holder.
    fn beyond_matches_the_cell_bounds<T: Voxel>(make: impl Fn(u64) -> T) {
        if !crate::cpu::test_can_run("avx2", crate::cpu::has_avx2()) {
            return;
        }
        let dims = [9usize, 7, 6];
        let data: Vec<T> = (0..dims.iter().product::<usize>())
            .map(|i| make(i as u64))
            .collect();
        let g = Grid::new(&data, dims).unwrap();
        let s = Sampler::new(&g);
        let mut seed = 5u64;
        let mut seen = 0;
        for max in [true, false] {
            let cb = crate::minmax::CellBounds::build(&g, max);
            for _ in 0..3000 {
                let a = [0, 1, 2].map(|k| rnd(&mut seed) * (dims[k] + 2) as f32 - 1.5);
                let delta = [0, 1, 2].map(|_| (rnd(&mut seed) - 0.5) * 0.8);
                let j0 = (rnd(&mut seed) * 4.0) as i64;
                let m = 1 + (rnd(&mut seed) * 8.0) as usize % LANES;
                let lane = (rnd(&mut seed) * 8.0) as usize % LANES;
                let j = (j0 + lane as i64).min(j0 + m as i64 - 1) as f32;
                let best = s.trilinear([0, 1, 2].map(|k| a[k] + j * delta[k]));
                let best_j = j0 + (rnd(&mut seed) * 10.0) as i64 - 1;
                let ray = (a, delta);
                // SAFETY: AVX2 was checked above; the grid is tiny.
                let got = unsafe {
                    if max {
                        s.beyond8::<true>(&cb.values, cb.dims, ray, j0, m, best, best_j)
                    } else {
                        s.beyond8::<false>(&cb.values, cb.dims, ray, j0, m, best, best_j)
                    }
                };
                let Some(mask) = got else { continue };
                seen += 1;
                for lane in 0..LANES {
                    let j = j0 + lane as i64;
                    let want = lane < m && {
                        let p = [0, 1, 2].map(|k| a[k] + j as f32 * delta[k]);
                        let c = s.cell(p);
                        let bound =
                            cb.values[(c[2] * cb.dims[1] + c[1]) * cb.dims[0] + c[0]].to_f32();
                        let strict = if max { bound > best } else { bound < best };
                        strict || (bound == best && j < best_j)
                    };
                    assert_eq!(mask >> lane & 1 == 1, want, "lane {lane} of {m}");
                }
            }
        }
        assert!(seen > 4000, "{seen}");
    }

    #[test]
    fn beyond8_matches_the_cell_bounds() {
        beyond_matches_the_cell_bounds(|i| ((i * 37 + 11) % 251) as u8);
        beyond_matches_the_cell_bounds(|i| {
            (((i * 7919 + 3) % 65521) as u16 as i16).wrapping_sub(3)
        });
        beyond_matches_the_cell_bounds(|i| ((i * 37 % 101) as f32 - 50.0) * 0.37);
    }

    /// A grid one voxel wide in x has no x neighbour to pair with: the one-voxel gathers run,
    /// and still equal the scalar method.
    #[test]
    fn single_column_grids_take_the_unpaired_gathers() {
        if !crate::cpu::test_can_run("avx2", crate::cpu::has_avx2()) {
            return;
        }
        let dims = [1usize, 9, 7];
        let data: Vec<u16> = (0..63).map(|i| (i * 7919 % 6553) as u16).collect();
        let g = Grid::new(&data, dims).unwrap();
        let s = Sampler::new(&g);
        let mut seed = 11u64;
        let mut taken = 0;
        for _ in 0..500 {
            let a = [0.0, rnd(&mut seed) * 6.0, rnd(&mut seed) * 4.0];
            let delta = [
                0.0,
                (rnd(&mut seed) - 0.5) * 0.6,
                (rnd(&mut seed) - 0.5) * 0.6,
            ];
            let mut v = [f32::NAN; LANES];
            // SAFETY: AVX2 was checked above; the grid is tiny.
            if unsafe { s.trilinear8(a, delta, 0, 7, &mut v) } {
                taken += 1;
                for (lane, &got) in v.iter().enumerate() {
                    let p = [0, 1, 2].map(|k| a[k] + lane as f32 * delta[k]);
                    assert_eq!(got.to_bits(), s.trilinear(p).to_bits(), "{p:?}");
                }
            }
        }
        assert!(taken > 100, "{taken}");
    }

    #[test]
    fn u8_lanes_equal_scalar() {
        lanes_equal_scalar(|i| ((i * 37 + 11) % 251) as u8);
    }

    #[test]
    fn u16_lanes_equal_scalar() {
        lanes_equal_scalar(|i| ((i * 7919 + 3) % 65521) as u16);
    }

    #[test]
    fn i16_lanes_equal_scalar() {
        lanes_equal_scalar(|i| (((i * 7919 + 3) % 65521) as u16 as i16).wrapping_sub(3));
    }

    #[test]
    fn f32_lanes_equal_scalar() {
        lanes_equal_scalar(|i| ((i * 37 % 101) as f32 - 50.0) * 0.37);
    }
}
