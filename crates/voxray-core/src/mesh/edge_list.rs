//! A slab's crossed edges as a list, and the vertex kernel that takes them sixteen at a time
//! with AVX-512.
//!
//! The list holds, per edge in the order its vertex is numbered, its first grid point, its
//! axis and that point's element index, one array each; it is made a word of a bit row at a
//! time (the word's set bits compressed into positions), so the kernel loads sixteen edges
//! by plain vector loads. The kernel ([`EdgeMaths::vertices16`]) is
//! [`EdgeMaths::vertices8`] on twice the lanes: the same voxels read, the same operations in
//! the same order (no fused multiply-adds), so the mesh is the same to the bit whichever path
//! made a vertex.

use std::arch::x86_64::*;

use glam::{DMat3, Mat3};

use crate::mesh::edge_vertices::{each3, EdgeMaths, VertexSlots};
use crate::volume::{Voxel, VoxelKind};

/// Edges per call of [`EdgeMaths::vertices16`].
pub(crate) const WIDE: usize = 16;

/// Room past the list's end that every array keeps: a word's pushes write whole vectors of
/// 16 (up to 64 edges), and the kernel loads sixteen from any edge.
const SLACK: usize = 64;

/// A slab's crossed edges in the order their vertices are numbered (see the module docs).
#[derive(Default)]
pub(crate) struct EdgeList {
    len: usize,
    x: Vec<i32>,
    j: Vec<i32>,
    k: Vec<i32>,
    axis: Vec<i32>,
    at: Vec<u64>,
}

impl EdgeList {
    pub(crate) const fn new() -> Self {
        EdgeList {
            len: 0,
            x: Vec::new(),
            j: Vec::new(),
            k: Vec::new(),
            axis: Vec::new(),
            at: Vec::new(),
        }
    }

    /// Empty the list, with room for `n` edges. The arrays never shrink, so a thread's list
    /// is zeroed once, not per slab.
    pub(crate) fn reset(&mut self, n: usize) {
        self.len = 0;
        self.grow(n + SLACK);
    }

    fn grow(&mut self, n: usize) {
        if self.x.len() < n {
            self.x.resize(n, 0);
            self.j.resize(n, 0);
            self.k.resize(n, 0);
            self.axis.resize(n, 0);
            self.at.resize(n, 0);
        }
    }

    /// Edges held.
    pub(crate) fn len(&self) -> usize {
        self.len
    }

    /// Edge `i`: its first grid point and its axis.
    pub(crate) fn edge(&self, i: usize) -> ([usize; 3], usize) {
        (
            [self.x[i], self.j[i], self.k[i]].map(|v| v as usize),
            self.axis[i] as usize,
        )
    }

    /// Append one edge (the tests build lists this way).
    #[cfg(test)]
    pub(crate) fn push(&mut self, p: [usize; 3], axis: usize, at: usize) {
        self.grow(self.len + SLACK);
        let i = self.len;
        (self.x[i], self.j[i], self.k[i]) = (p[0] as i32, p[1] as i32, p[2] as i32);
        (self.axis[i], self.at[i]) = (axis as i32, at as u64);
        self.len += 1;
    }

    /// Append the edges of the set bits of `bits`: bit `b` is the edge from grid point
    /// `(x0 + b, j, k)` along `axis`, whose element index is `row_at + x0 + b`.
    ///
    /// # Safety
    /// The CPU must have AVX-512 F, BW and VBMI2.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512vbmi2")]
    pub(crate) unsafe fn push_word(
        &mut self,
        bits: u64,
        x0: usize,
        [j, k, axis]: [usize; 3],
        row_at: usize,
    ) {
        let n = bits.count_ones() as usize;
        let start = self.len;
        self.grow(start + SLACK);
        let iota: [u8; 64] = std::array::from_fn(|b| b as u8);
        let mut offsets = [0u8; 64];
        // SAFETY: both arrays hold 64 bytes, one vector.
        unsafe {
            let all = _mm512_loadu_si512(iota.as_ptr() as *const __m512i);
            let set = _mm512_maskz_compress_epi8(bits, all);
            _mm512_storeu_si512(offsets.as_mut_ptr() as *mut __m512i, set);
        }
        let x0v = _mm512_set1_epi32(x0 as i32);
        let at0 = _mm512_set1_epi64((row_at + x0) as i64);
        let row = [j, k, axis].map(|v| _mm512_set1_epi32(v as i32));
        for c in 0..n.div_ceil(16) {
            let at = start + 16 * c;
            // SAFETY: `at + 16 <= start + 64`, within the arrays (grown to `start + SLACK`
            // just now); `offsets` has 16 bytes from `16 c`.
            unsafe {
                let b = _mm_loadu_si128(offsets.as_ptr().add(16 * c) as *const __m128i);
                let off = _mm512_cvtepu8_epi32(b);
                let put = |v: &mut Vec<i32>, x: __m512i| {
                    _mm512_storeu_si512(v.as_mut_ptr().add(at) as *mut __m512i, x)
                };
                put(&mut self.x, _mm512_add_epi32(off, x0v));
                put(&mut self.j, row[0]);
                put(&mut self.k, row[1]);
                put(&mut self.axis, row[2]);
                let to = self.at.as_mut_ptr().add(at) as *mut __m512i;
                let lo = _mm512_cvtepu32_epi64(_mm512_castsi512_si256(off));
                let hi = _mm512_cvtepu32_epi64(_mm512_extracti64x4_epi64::<1>(off));
                _mm512_storeu_si512(to, _mm512_add_epi64(lo, at0));
                _mm512_storeu_si512(to.add(1), _mm512_add_epi64(hi, at0));
            }
        }
        self.len += n;
    }
}

/// Elements `idx`, `idx + 1`, ... `idx + N - 1` of every lane (element offsets from `base`) as
/// f32, `N` at most 4: one four-byte gather for `u8`, one per two elements for 16 bits.
///
/// # Safety
/// AVX-512 F must be available, `T` an integer type, and for every lane the four bytes at
/// each element `idx + 2 m` (16 bits) or at `idx` (`u8`) must lie inside one allocation.
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn run16<T: Voxel, const N: usize>(base: *const T, idx: __m512i) -> [__m512; N] {
    let gather = |at: __m512i| -> __m512i {
        // SAFETY: the caller keeps every lane's four-byte read inside the allocation.
        unsafe {
            match T::KIND {
                VoxelKind::U8 => _mm512_i32gather_epi32::<1>(at, base as *const i32),
                _ => _mm512_i32gather_epi32::<2>(at, base as *const i32),
            }
        }
    };
    let mut out = [_mm512_setzero_ps(); N];
    match T::KIND {
        VoxelKind::U8 => {
            let w = gather(idx);
            let byte = _mm512_set1_epi32(0xFF);
            for (n, v) in out.iter_mut().enumerate() {
                let shifted = _mm512_srlv_epi32(w, _mm512_set1_epi32(8 * n as i32));
                *v = _mm512_cvtepi32_ps(_mm512_and_si512(shifted, byte));
            }
        }
        VoxelKind::U16 | VoxelKind::I16 => {
            for pair in 0..N.div_ceil(2) {
                let w = gather(_mm512_add_epi32(idx, _mm512_set1_epi32(2 * pair as i32)));
                let (lo, hi) = if T::KIND == VoxelKind::U16 {
                    (
                        _mm512_and_si512(w, _mm512_set1_epi32(0xFFFF)),
                        _mm512_srli_epi32::<16>(w),
                    )
                } else {
                    (
                        _mm512_srai_epi32::<16>(_mm512_slli_epi32::<16>(w)),
                        _mm512_srai_epi32::<16>(w),
                    )
                };
                out[2 * pair] = _mm512_cvtepi32_ps(lo);
                if 2 * pair + 1 < N {
                    out[2 * pair + 1] = _mm512_cvtepi32_ps(hi);
                }
            }
        }
        VoxelKind::F32 => unreachable!("the vector vertex kernel takes integer voxels"),
    }
    out
}

/// Output register `m` of three `L`-lane vectors x, y, z interleaved lane after lane
/// (x0 y0 z0 x1 ...): per position, the index into x and y concatenated (`L` lanes each)
/// and the lane of z, and which positions take z.
const fn interleave_plan<const L: usize>(m: usize) -> ([i64; L], [i64; L], u32) {
    let (mut xy, mut z, mut zs) = ([0i64; L], [0i64; L], 0u32);
    let mut i = 0;
    while i < L {
        let v = m * L + i;
        let (lane, comp) = ((v / 3) as i64, v % 3);
        if comp == 2 {
            z[i] = lane;
            zs |= 1 << i;
        } else {
            xy[i] = lane + (comp * L) as i64;
        }
        i += 1;
    }
    (xy, z, zs)
}

const PLAN_PD: [([i64; 8], [i64; 8], u32); 3] = [
    interleave_plan::<8>(0),
    interleave_plan::<8>(1),
    interleave_plan::<8>(2),
];
const PLAN_PS: [([i64; 16], [i64; 16], u32); 3] = [
    interleave_plan::<16>(0),
    interleave_plan::<16>(1),
    interleave_plan::<16>(2),
];

/// Eight lanes of three f64 components as 24 consecutive values, lane after lane.
#[inline]
#[target_feature(enable = "avx512f")]
fn interleave3_pd(v: [__m512d; 3]) -> [__m512d; 3] {
    each3(|m| {
        let (xy, z, zs) = PLAN_PD[m];
        // SAFETY: eight i64 each.
        let (xy, z) = unsafe {
            (
                _mm512_loadu_si512(xy.as_ptr() as *const __m512i),
                _mm512_loadu_si512(z.as_ptr() as *const __m512i),
            )
        };
        let t = _mm512_permutex2var_pd(v[0], xy, v[1]);
        _mm512_mask_permutexvar_pd(t, zs as u8, z, v[2])
    })
}

/// Sixteen lanes of three f32 components as 48 consecutive values, lane after lane.
#[inline]
#[target_feature(enable = "avx512f")]
fn interleave3_ps(v: [__m512; 3]) -> [__m512; 3] {
    each3(|m| {
        let (xy, z, zs) = PLAN_PS[m];
        let (xy, z) = (xy.map(|i| i as i32), z.map(|i| i as i32));
        // SAFETY: sixteen i32 each.
        let (xy, z) = unsafe {
            (
                _mm512_loadu_si512(xy.as_ptr() as *const __m512i),
                _mm512_loadu_si512(z.as_ptr() as *const __m512i),
            )
        };
        let t = _mm512_permutex2var_ps(v[0], xy, v[1]);
        _mm512_mask_permutexvar_ps(t, zs as u16, z, v[2])
    })
}

/// `m * v` as glam computes it (see `edge_vertices::mat_vec`), on eight f64 lanes.
#[inline]
#[target_feature(enable = "avx512f")]
fn mat_vec_pd(m: &DMat3, v: [__m512d; 3]) -> [__m512d; 3] {
    let c = m.to_cols_array();
    each3(|i| {
        let s = _mm512_set1_pd;
        let r = _mm512_mul_pd(s(c[i]), v[0]);
        let r = _mm512_add_pd(r, _mm512_mul_pd(s(c[3 + i]), v[1]));
        _mm512_add_pd(r, _mm512_mul_pd(s(c[6 + i]), v[2]))
    })
}

/// The same on sixteen f32 lanes.
#[inline]
#[target_feature(enable = "avx512f")]
fn mat_vec_ps(m: &Mat3, v: [__m512; 3]) -> [__m512; 3] {
    let c = m.to_cols_array();
    each3(|i| {
        let s = _mm512_set1_ps;
        let r = _mm512_mul_ps(s(c[i]), v[0]);
        let r = _mm512_add_ps(r, _mm512_mul_ps(s(c[3 + i]), v[1]));
        _mm512_add_ps(r, _mm512_mul_ps(s(c[6 + i]), v[2]))
    })
}

/// Bits `0 .. n.clamp(0, width)` of a mask.
fn low_bits(n: isize, width: usize) -> u32 {
    let n = n.clamp(0, width as isize) as u32;
    if n >= 32 {
        !0
    } else {
        (1u32 << n) - 1
    }
}

impl<T: Voxel> EdgeMaths<'_, T> {
    /// Position and unit normal of the vertices on edges `o .. o + n` of `list` (`n` =
    /// `slots`' length, 1 to [`WIDE`]), every one interior, into `slots`. Returns false,
    /// writing nothing, if an edge is not interior or the edges' voxels lie too far apart for
    /// `i32` offsets (the caller then takes the one-vertex code).
    ///
    /// # Safety
    /// The CPU must have AVX-512 F and DQ, and [`Self::usable`] must be true.
    #[target_feature(enable = "avx512f,avx512dq")]
    pub(crate) unsafe fn vertices16(
        &self,
        list: &EdgeList,
        o: usize,
        slots: VertexSlots<'_>,
    ) -> bool {
        let n = slots.positions.len();
        if !(1..=WIDE).contains(&n)
            || slots.normals.len() != n
            || o + n > list.len
            || o + WIDE > list.x.len()
        {
            return false;
        }
        let [nx, ny, nz] = self.dims;
        let plane = nx * ny;
        let live = low_bits(n as isize, WIDE) as u16;
        // Lanes past the edges repeat the first.
        let lanes = |v: &[i32]| {
            // SAFETY: `o + WIDE` is within every array (checked above).
            let all = unsafe { _mm512_loadu_si512(v.as_ptr().add(o) as *const __m512i) };
            _mm512_mask_blend_epi32(live, _mm512_set1_epi32(v[o]), all)
        };
        let p = [lanes(&list.x), lanes(&list.j), lanes(&list.k)];
        let axis = lanes(&list.axis);
        let along: [__mmask16; 3] =
            each3(|c| _mm512_cmpeq_epi32_mask(axis, _mm512_set1_epi32(c as i32)));
        // Interior: both neighbours on every axis at both ends, 1 <= p and p + along <= n - 2.
        let dims = [nx, ny, nz];
        let mut outside: __mmask16 = 0;
        for c in 0..3 {
            let q = _mm512_mask_add_epi32(p[c], along[c], p[c], _mm512_set1_epi32(1));
            outside |= _mm512_cmplt_epi32_mask(p[c], _mm512_set1_epi32(1));
            outside |= _mm512_cmpgt_epi32_mask(q, _mm512_set1_epi32(dims[c] as i32 - 2));
        }
        if outside != 0 {
            return false;
        }
        // As in `vertices8`: every voxel read is an end of an interior edge or a neighbour of
        // one, and a four-byte read takes up to `over` elements beyond the furthest of them.
        let over = if T::KIND == VoxelKind::U8 { 3 } else { 1 };
        let stride = [1, nx, plane];
        let step = (0..3).fold(_mm512_setzero_si512(), |acc, c| {
            _mm512_mask_mov_epi32(acc, along[c], _mm512_set1_epi32(stride[c] as i32))
        });
        let first = _mm512_set1_epi64(list.at[o] as i64);
        // SAFETY: `o + WIDE` is within `at` (checked above): two vectors of eight.
        let (at_lo, at_hi) = unsafe {
            let from = list.at.as_ptr().add(o) as *const __m512i;
            (
                _mm512_mask_blend_epi64(live as u8, first, _mm512_loadu_si512(from)),
                _mm512_mask_blend_epi64((live >> 8) as u8, first, _mm512_loadu_si512(from.add(1))),
            )
        };
        let step_lo = _mm512_cvtepu32_epi64(_mm512_castsi512_si256(step));
        let step_hi = _mm512_cvtepu32_epi64(_mm512_extracti64x4_epi64::<1>(step));
        let lowest = _mm512_reduce_min_epu64(_mm512_min_epu64(at_lo, at_hi)) as usize;
        let far = _mm512_reduce_max_epu64(_mm512_max_epu64(
            _mm512_add_epi64(at_lo, step_lo),
            _mm512_add_epi64(at_hi, step_hi),
        )) as usize;
        let top = far + plane + over;
        if lowest < plane || top >= self.data.len() || top - lowest >= (i32::MAX / 2) as usize {
            return false;
        }
        let from = lowest - plane;
        // SAFETY: `from` is below the lowest edge's element, so inside the grid.
        let base = unsafe { self.data.as_ptr().add(from) };
        let fromv = _mm512_set1_epi64(from as i64);
        let at = _mm512_inserti64x4::<1>(
            _mm512_castsi256_si512(_mm512_cvtepi64_epi32(_mm512_sub_epi64(at_lo, fromv))),
            _mm512_cvtepi64_epi32(_mm512_sub_epi64(at_hi, fromv)),
        );
        let at_q = _mm512_add_epi32(at, step);
        let shift = |v: __m512i, d: usize| _mm512_add_epi32(v, _mm512_set1_epi32(d as i32));
        let back = |v: __m512i, d: usize| _mm512_sub_epi32(v, _mm512_set1_epi32(d as i32));
        // SAFETY (every `run16`): each reads voxels at or beside an interior edge's ends,
        // inside the grid, plus at most `over` elements beyond the furthest, below `top`.
        let (a, b, da, db) = unsafe {
            let [xam, a, xap] = run16::<T, 3>(base, back(at, 1));
            let [xbm, b, xbp] = run16::<T, 3>(base, back(at_q, 1));
            let one = |v: __m512i| run16::<T, 1>(base, v)[0];
            let diff = |v: __m512i, d: usize| _mm512_sub_ps(one(shift(v, d)), one(back(v, d)));
            (
                a,
                b,
                [_mm512_sub_ps(xap, xam), diff(at, nx), diff(at, plane)],
                [_mm512_sub_ps(xbp, xbm), diff(at_q, nx), diff(at_q, plane)],
            )
        };
        // The fraction along the edge and the normal, as `fraction_and_normal`.
        let (zero, one) = (_mm512_setzero_ps(), _mm512_set1_ps(1.0));
        let t = _mm512_div_ps(
            _mm512_sub_ps(_mm512_set1_ps(self.level), a),
            _mm512_sub_ps(b, a),
        );
        let t = _mm512_min_ps(_mm512_max_ps(zero, t), one);
        let u = _mm512_sub_ps(one, t);
        let g = each3(|c| {
            let s = _mm512_add_ps(_mm512_mul_ps(da[c], u), _mm512_mul_ps(db[c], t));
            _mm512_mul_ps(s, _mm512_set1_ps(0.5))
        });
        let g = mat_vec_ps(&self.grad_to_world, g);
        let len2 = _mm512_add_ps(
            _mm512_add_ps(_mm512_mul_ps(g[0], g[0]), _mm512_mul_ps(g[1], g[1])),
            _mm512_mul_ps(g[2], g[2]),
        );
        let r = _mm512_div_ps(_mm512_set1_ps(-1.0), _mm512_sqrt_ps(len2));
        let lit = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(len2, zero);
        let nrm = interleave3_ps(each3(|c| _mm512_maskz_mul_ps(lit, g[c], r)));
        // The positions, eight lanes at a time in f64, as `half_positions`.
        let o3 = self.origin.to_array();
        let positions = |high: bool| -> [__m512d; 3] {
            let half_ps = |v: __m512| {
                if high {
                    _mm512_extractf32x8_ps::<1>(v)
                } else {
                    _mm512_castps512_ps256(v)
                }
            };
            let half_i = |v: __m512i| {
                if high {
                    _mm512_extracti64x4_epi64::<1>(v)
                } else {
                    _mm512_castsi512_si256(v)
                }
            };
            let th = _mm512_cvtps_pd(half_ps(t));
            let idx = each3(|c| {
                let q = _mm512_add_pd(
                    _mm512_cvtepi32_pd(half_i(p[c])),
                    _mm512_set1_pd(self.offset[c] as f64),
                );
                let on = (along[c] >> if high { 8 } else { 0 }) as u8;
                _mm512_mask_add_pd(q, on, q, th)
            });
            let lin = mat_vec_pd(&self.to_world, idx);
            interleave3_pd(each3(|c| _mm512_add_pd(_mm512_set1_pd(o3[c]), lin[c])))
        };
        let to_p = slots.positions.as_mut_ptr() as *mut f64;
        let to_n = slots.normals.as_mut_ptr() as *mut f32;
        let values = 3 * n as isize;
        for h in 0..n.div_ceil(8) {
            for (m, v) in positions(h == 1).iter().enumerate() {
                let r = 3 * h + m;
                let mask = low_bits(values - 8 * r as isize, 8) as u8;
                if mask != 0 {
                    // SAFETY: `slots` holds `n` vertices of three f64, `3 n` values; the
                    // mask writes only those of register `r` (values `8 r ..`) below `3 n`,
                    // and the first of them exists.
                    unsafe { _mm512_mask_storeu_pd(to_p.add(8 * r), mask, *v) };
                }
            }
        }
        for (m, v) in nrm.iter().enumerate() {
            let mask = low_bits(values - 16 * m as isize, 16) as u16;
            if mask != 0 {
                // SAFETY: as above, for the `3 n` f32 of the normals.
                unsafe { _mm512_mask_storeu_ps(to_n.add(16 * m), mask, *v) };
            }
        }
        true
    }
}
