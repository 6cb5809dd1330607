//! Up to eight edge vertices at once, on any rows and axes: the voxels read by gathers (one
//! four-byte gather serves up to three neighbours along x), then the fraction along the edge
//! and the normal in eight f32 lanes, and the position in two halves of f64 lanes, by the same
//! operations in the same order as the one-vertex code of marching cubes (no fused
//! multiply-adds), so the mesh is the same to the bit whichever path made a vertex. The
//! integer voxels' values and differences are exact in f32.

use std::arch::x86_64::*;
use std::mem::MaybeUninit;

use glam::{DMat3, DVec3, Mat3};

use crate::mesh::NAN_END;
use crate::volume::{Voxel, VoxelKind};

/// Vertices per call.
pub(crate) const LANES: usize = 8;

/// What the vertex maths needs from the marching-cubes context.
pub(crate) struct EdgeMaths<'a, T> {
    pub data: &'a [T],
    pub dims: [usize; 3],
    pub level: f32,
    /// Global index of local voxel `(0, 0, 0)`.
    pub offset: [usize; 3],
    pub origin: DVec3,
    pub to_world: DMat3,
    pub grad_to_world: Mat3,
}

/// Where a batch's vertices go: one slot per vertex, as many as the batch has.
pub(crate) struct VertexSlots<'o> {
    pub positions: &'o mut [MaybeUninit<[f64; 3]>],
    pub normals: &'o mut [MaybeUninit<[f32; 3]>],
}

/// `[f(0), f(1), f(2)]`. Unlike `[0, 1, 2].map(f)`, whose generic body LLVM may leave out of
/// line (where a vector closure compiled for AVX2 cannot be inlined into it), this is always
/// inlined into the kernel, and `f` with it.
#[inline(always)]
pub(crate) fn each3<R>(mut f: impl FnMut(usize) -> R) -> [R; 3] {
    [f(0), f(1), f(2)]
}

/// `m * v` as glam computes it: `x_axis * v.x + y_axis * v.y + z_axis * v.z`, per component.
#[inline]
#[target_feature(enable = "avx2")]
fn mat_vec(m: &DMat3, v: [__m256d; 3]) -> [__m256d; 3] {
    let c = m.to_cols_array();
    each3(|i| {
        let s = _mm256_set1_pd;
        let r = _mm256_mul_pd(s(c[i]), v[0]);
        let r = _mm256_add_pd(r, _mm256_mul_pd(s(c[3 + i]), v[1]));
        _mm256_add_pd(r, _mm256_mul_pd(s(c[6 + i]), v[2]))
    })
}

/// [`mat_vec`] in f32, on eight lanes.
#[inline]
#[target_feature(enable = "avx2")]
fn mat_vec8(m: &Mat3, v: [__m256; 3]) -> [__m256; 3] {
    let c = m.to_cols_array();
    each3(|i| {
        let s = _mm256_set1_ps;
        let r = _mm256_mul_ps(s(c[i]), v[0]);
        let r = _mm256_add_ps(r, _mm256_mul_ps(s(c[3 + i]), v[1]));
        _mm256_add_ps(r, _mm256_mul_ps(s(c[6 + i]), v[2]))
    })
}

/// Lanes `0..4` (`HIGH == 0`) or `4..8` of `v`, widened to f64.
#[inline]
#[target_feature(enable = "avx2")]
fn half<const HIGH: i32>(v: __m256) -> __m256d {
    _mm256_cvtps_pd(_mm256_extractf128_ps::<HIGH>(v))
}

/// Elements `idx`, `idx + 1`, ... `idx + N - 1` of every lane (element offsets from `base`) as
/// f32, `N` at most 4: one four-byte gather for `u8`, one per two elements for 16 bits.
///
/// # Safety
/// AVX2 must be available, `T` an integer type, and for every lane the four bytes at each
/// element `idx + 2 m` (16 bits) or at `idx` (`u8`) must lie inside one allocation.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn run<T: Voxel, const N: usize>(base: *const T, idx: __m256i) -> [__m256; N] {
    let gather = |at: __m256i| -> __m256i {
        // SAFETY: the caller keeps every lane's four-byte read inside the allocation.
        unsafe {
            match T::KIND {
                VoxelKind::U8 => _mm256_i32gather_epi32::<1>(base as *const i32, at),
                _ => _mm256_i32gather_epi32::<2>(base as *const i32, at),
            }
        }
    };
    let mut out = [_mm256_setzero_ps(); N];
    match T::KIND {
        VoxelKind::U8 => {
            let w = gather(idx);
            let byte = _mm256_set1_epi32(0xFF);
            for (n, v) in out.iter_mut().enumerate() {
                let shifted = _mm256_srlv_epi32(w, _mm256_set1_epi32(8 * n as i32));
                *v = _mm256_cvtepi32_ps(_mm256_and_si256(shifted, byte));
            }
        }
        VoxelKind::U16 | VoxelKind::I16 => {
            for pair in 0..N.div_ceil(2) {
                let w = gather(_mm256_add_epi32(idx, _mm256_set1_epi32(2 * pair as i32)));
                let (lo, hi) = if T::KIND == VoxelKind::U16 {
                    (
                        _mm256_and_si256(w, _mm256_set1_epi32(0xFFFF)),
                        _mm256_srli_epi32::<16>(w),
                    )
                } else {
                    (
                        _mm256_srai_epi32::<16>(_mm256_slli_epi32::<16>(w)),
                        _mm256_srai_epi32::<16>(w),
                    )
                };
                out[2 * pair] = _mm256_cvtepi32_ps(lo);
                if 2 * pair + 1 < N {
                    out[2 * pair + 1] = _mm256_cvtepi32_ps(hi);
                }
            }
        }
        VoxelKind::F32 => unreachable!("the vector vertex kernel takes integer voxels"),
    }
    out
}

/// Up to [`LANES`] interior edges, in the order their vertices are numbered: any rows, any
/// axes. Lane by lane, for the vector kernel to load as they are.
pub(crate) struct Batch {
    /// Edges held.
    pub n: usize,
    /// Per lane: the edge's first grid point per axis, its axis, and that point's element
    /// index.
    p: [[i32; LANES]; 3],
    axis: [i32; LANES],
    at: [usize; LANES],
}

impl Batch {
    pub(crate) fn new() -> Self {
        Batch {
            n: 0,
            p: [[0; LANES]; 3],
            axis: [0; LANES],
            at: [0; LANES],
        }
    }

    /// Add the edge from grid point `p` (element `at`) along `axis`; returns whether the
    /// batch is now full. The grid's sides must fit an `i32` ([`EdgeMaths::usable`]).
    #[inline(always)]
    pub(crate) fn push(&mut self, p: [usize; 3], axis: usize, at: usize) -> bool {
        for (c, &v) in p.iter().enumerate() {
            self.p[c][self.n] = v as i32;
        }
        self.axis[self.n] = axis as i32;
        self.at[self.n] = at;
        self.n += 1;
        self.n == LANES
    }

    /// The edges held, as `(grid point, axis)`.
    pub(crate) fn edges(&self) -> impl Iterator<Item = ([usize; 3], usize)> + '_ {
        (0..self.n).map(|l| {
            (
                [0, 1, 2].map(|c| self.p[c][l] as usize),
                self.axis[l] as usize,
            )
        })
    }
}

/// Four lanes of three components each (`v[c]`, lanes in order) as twelve consecutive values,
/// lane after lane.
#[inline]
#[target_feature(enable = "avx2")]
fn interleave3(v: [__m256d; 3]) -> [__m256d; 3] {
    let xy_even = _mm256_unpacklo_pd(v[0], v[1]); // x0 y0 x2 y2
    let xy_odd = _mm256_unpackhi_pd(v[0], v[1]); // x1 y1 x3 y3
    let zx = _mm256_unpacklo_pd(v[2], xy_odd); // z0 x1 z2 x3
    let yz = _mm256_unpackhi_pd(xy_odd, v[2]); // y1 z1 y3 z3
    [
        _mm256_permute2f128_pd::<0x20>(xy_even, zx), // x0 y0 z0 x1
        _mm256_permute2f128_pd::<0x30>(yz, xy_even), // y1 z1 x2 y2
        _mm256_permute2f128_pd::<0x31>(zx, yz),      // z2 x3 y3 z3
    ]
}

/// [`interleave3`] for four f32 lanes.
#[inline]
#[target_feature(enable = "avx2")]
fn interleave3_ps([x, y, z]: [__m128; 3]) -> [__m128; 3] {
    let xy_lo = _mm_unpacklo_ps(x, y); // x0 y0 x1 y1
    let xy_hi = _mm_unpackhi_ps(x, y); // x2 y2 x3 y3
    let z0_x1 = _mm_shuffle_ps::<0b01_01_00_00>(z, x); // z0 z0 x1 x1
    let y1_z1 = _mm_shuffle_ps::<0b01_01_01_01>(y, z); // y1 y1 z1 z1
    let z2_x3 = _mm_shuffle_ps::<0b11_11_10_10>(z, x); // z2 z2 x3 x3
    let y3_z3 = _mm_shuffle_ps::<0b11_11_11_11>(y, z); // y3 y3 z3 z3
    [
        _mm_shuffle_ps::<0b10_00_01_00>(xy_lo, z0_x1), // x0 y0 z0 x1
        _mm_shuffle_ps::<0b01_00_10_00>(y1_z1, xy_hi), // y1 z1 x2 y2
        _mm_shuffle_ps::<0b10_00_10_00>(z2_x3, y3_z3), // z2 x3 y3 z3
    ]
}

impl<T: Voxel> EdgeMaths<'_, T> {
    /// Whether the kernel can take this grid at all: integer voxels (a NaN would not come
    /// through the vector clamp as it does through the scalar one), and element offsets
    /// within a slab of up to eight planes that fit an `i32` lane.
    pub(crate) fn usable(&self) -> bool {
        let [nx, ny, _] = self.dims;
        T::KIND != VoxelKind::F32
            && nx
                .checked_mul(ny)
                .and_then(|p| p.checked_mul(8))
                .is_some_and(|r| r < i32::MAX as usize)
    }

    /// Whether the edge from `p` along `axis` has both neighbours on every axis at both ends
    /// (the vertices [`Self::vertices8`] takes; it checks as much itself).
    #[cfg(test)]
    pub(crate) fn interior(&self, p: [usize; 3], axis: usize) -> bool {
        let [nx, ny, nz] = self.dims;
        let q = [0, 1, 2].map(|a| p[a] + (a == axis) as usize);
        p[0] > 0 && p[1] > 0 && p[2] > 0 && q[0] + 1 < nx && q[1] + 1 < ny && q[2] + 1 < nz
    }

    /// Position and unit normal of the vertices on the batch's edges, every one interior
    /// (both neighbours on every axis at both ends), into `slots` (one per edge). Returns
    /// false, writing nothing, if an edge is not interior or the batch's voxels lie too far
    /// apart for `i32` offsets (the caller then takes the one-vertex code).
    ///
    /// # Safety
    /// AVX2 must be available, and [`Self::usable`] true.
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn vertices8(&self, batch: &Batch, slots: VertexSlots<'_>) -> bool {
        let n = batch.n;
        if !(1..=LANES).contains(&n) || slots.positions.len() != n || slots.normals.len() != n {
            return false;
        }
        let [nx, ny, nz] = self.dims;
        let plane = nx * ny;
        let load_i = |v: &[i32; LANES]| {
            // SAFETY: eight i32.
            unsafe { _mm256_loadu_si256(v.as_ptr() as *const __m256i) }
        };
        // Lanes past the batch repeat its first edge.
        let live = _mm256_cmpgt_epi32(
            _mm256_set1_epi32(n as i32),
            _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
        );
        let fill = |v: __m256i, first: i32| _mm256_blendv_epi8(_mm256_set1_epi32(first), v, live);
        let p = each3(|c| fill(load_i(&batch.p[c]), batch.p[c][0]));
        let axis = fill(load_i(&batch.axis), batch.axis[0]);
        let along = each3(|c| _mm256_cmpeq_epi32(axis, _mm256_set1_epi32(c as i32)));
        // Interior: both neighbours on every axis at both ends, 1 <= p and p + along <= n - 2
        // (along is -1 on the edge's axis).
        let dims = [nx, ny, nz];
        let mut outside = _mm256_setzero_si256();
        for c in 0..3 {
            let q = _mm256_sub_epi32(p[c], along[c]);
            let low = _mm256_cmpgt_epi32(_mm256_set1_epi32(1), p[c]);
            let high = _mm256_cmpgt_epi32(q, _mm256_set1_epi32(dims[c] as i32 - 2));
            outside = _mm256_or_si256(outside, _mm256_or_si256(low, high));
        }
        if _mm256_testz_si256(outside, outside) == 0 {
            return false;
        }
        // Every voxel read below is an end of an interior edge (checked just now) or a
        // neighbour of one, so inside the grid; a four-byte read takes up to `over` elements
        // beyond the furthest of them. Offsets are taken from a plane below the lowest edge.
        let over = if T::KIND == VoxelKind::U8 { 3 } else { 1 };
        let stride = [1, nx, plane];
        let (mut lowest, mut far) = (usize::MAX, 0);
        for l in 0..n {
            lowest = lowest.min(batch.at[l]);
            far = far.max(batch.at[l] + stride[batch.axis[l] as usize]);
        }
        // The furthest voxel read is the far end's neighbour in the next plane.
        let top = far + plane + over;
        if lowest < plane || top >= self.data.len() || top - lowest >= (i32::MAX / 2) as usize {
            return false;
        }
        let from = lowest - plane;
        // SAFETY: `from` is below the lowest edge's element, so inside the grid.
        let base = unsafe { self.data.as_ptr().add(from) };
        let mut at = [0i32; LANES];
        for (l, a) in at.iter_mut().enumerate() {
            *a = (batch.at[if l < n { l } else { 0 }] - from) as i32;
        }
        let at = load_i(&at);
        let step = (0..3).fold(_mm256_setzero_si256(), |acc, c| {
            let s = _mm256_and_si256(along[c], _mm256_set1_epi32(stride[c] as i32));
            _mm256_or_si256(acc, s)
        });
        let at_q = _mm256_add_epi32(at, step);
        let shift = |v: __m256i, d: usize| _mm256_add_epi32(v, _mm256_set1_epi32(d as i32));
        let back = |v: __m256i, d: usize| _mm256_sub_epi32(v, _mm256_set1_epi32(d as i32));
        // SAFETY (every `run`): each reads voxels at or beside an interior edge's ends, inside
        // the grid, plus at most `over` elements beyond the furthest, below `top`.
        let (a, b, da, db) = unsafe {
            let [xam, a, xap] = run::<T, 3>(base, back(at, 1));
            let [xbm, b, xbp] = run::<T, 3>(base, back(at_q, 1));
            let one = |v: __m256i| run::<T, 1>(base, v)[0];
            let diff = |v: __m256i, d: usize| _mm256_sub_ps(one(shift(v, d)), one(back(v, d)));
            (
                a,
                b,
                [_mm256_sub_ps(xap, xam), diff(at, nx), diff(at, plane)],
                [_mm256_sub_ps(xbp, xbm), diff(at_q, nx), diff(at_q, plane)],
            )
        };
        let lanes = Lanes {
            a,
            b,
            da,
            db,
            p,
            along,
        };
        // Lane after lane: x, y, z of each position, and of each normal.
        let mut pos = [_mm256_setzero_pd(); 6];
        let mut nrm = [_mm_setzero_ps(); 6];
        let (t, n8) = self.fraction_and_normal(&lanes);
        pos[..3].copy_from_slice(&self.half_positions::<0>(&lanes, t));
        pos[3..].copy_from_slice(&self.half_positions::<1>(&lanes, t));
        nrm[..3].copy_from_slice(&interleave3_ps(each3(|c| _mm256_castps256_ps128(n8[c]))));
        nrm[3..].copy_from_slice(&interleave3_ps(each3(|c| {
            _mm256_extractf128_ps::<1>(n8[c])
        })));
        if n == LANES {
            let to_p = slots.positions.as_mut_ptr() as *mut f64;
            let to_n = slots.normals.as_mut_ptr() as *mut f32;
            for m in 0..6 {
                // SAFETY: eight slots of three f64 and of three f32 each: 24 values apiece,
                // contiguous (arrays have no padding), of which these are the `m`-th four.
                unsafe {
                    _mm256_storeu_pd(to_p.add(4 * m), pos[m]);
                    _mm_storeu_ps(to_n.add(4 * m), nrm[m]);
                }
            }
        } else {
            let (mut ps, mut ns) = ([0f64; 3 * LANES], [0f32; 3 * LANES]);
            for m in 0..6 {
                // SAFETY: 24 values apiece, of which these are the `m`-th four.
                unsafe {
                    _mm256_storeu_pd(ps.as_mut_ptr().add(4 * m), pos[m]);
                    _mm_storeu_ps(ns.as_mut_ptr().add(4 * m), nrm[m]);
                }
            }
            for l in 0..n {
                let three = |v: &[f64]| [v[3 * l], v[3 * l + 1], v[3 * l + 2]];
                slots.positions[l].write(three(&ps));
                slots.normals[l].write([ns[3 * l], ns[3 * l + 1], ns[3 * l + 2]]);
            }
        }
        true
    }

    /// The fraction along each edge where the level crosses, and the unit normal (per axis),
    /// of [`Self::vertices8`]'s lanes.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn fraction_and_normal(&self, lanes: &Lanes) -> (__m256, [__m256; 3]) {
        let (zero, one) = (_mm256_setzero_ps(), _mm256_set1_ps(1.0));
        let (a, b) = (lanes.a, lanes.b);
        let t = _mm256_div_ps(
            _mm256_sub_ps(_mm256_set1_ps(self.level), a),
            _mm256_sub_ps(b, a),
        );
        // An edge to a missing (NaN) voxel: see `NAN_END`.
        let missing = _mm256_cmp_ps::<_CMP_UNORD_Q>(t, t);
        // `t.clamp(0, 1)`: maxps and minps return their second operand unless the comparison
        // holds, which keeps a -0 as the clamp does.
        let t = _mm256_min_ps(_mm256_max_ps(zero, t), one);
        let t = _mm256_blendv_ps(t, _mm256_set1_ps(NAN_END), missing);
        // (da (1 - t) + db t) / 2, then to world units; on an edge to a missing voxel, the
        // unit step from it towards the other end, scaled as the differences are.
        let u = _mm256_sub_ps(one, t);
        let towards_a = _mm256_blendv_ps(
            _mm256_set1_ps(-0.5),
            _mm256_set1_ps(0.5),
            _mm256_cmp_ps::<_CMP_UNORD_Q>(a, a),
        );
        let g = each3(|c| {
            let s = _mm256_add_ps(_mm256_mul_ps(lanes.da[c], u), _mm256_mul_ps(lanes.db[c], t));
            let s = _mm256_mul_ps(s, _mm256_set1_ps(0.5));
            let step = _mm256_and_ps(_mm256_castsi256_ps(lanes.along[c]), towards_a);
            _mm256_blendv_ps(s, step, missing)
        });
        let g = mat_vec8(&self.grad_to_world, g);
        let len2 = _mm256_add_ps(
            _mm256_add_ps(_mm256_mul_ps(g[0], g[0]), _mm256_mul_ps(g[1], g[1])),
            _mm256_mul_ps(g[2], g[2]),
        );
        let r = _mm256_div_ps(_mm256_set1_ps(-1.0), _mm256_sqrt_ps(len2));
        let lit = _mm256_cmp_ps::<_CMP_GT_OQ>(len2, zero);
        (t, each3(|c| _mm256_and_ps(lit, _mm256_mul_ps(g[c], r))))
    }

    /// Lanes `4 HIGH .. 4 HIGH + 4` of [`Self::vertices8`]'s positions, at fractions `t`
    /// along the edges, as twelve values lane after lane.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn half_positions<const HIGH: i32>(&self, lanes: &Lanes, t: __m256) -> [__m256d; 3] {
        let t = half::<HIGH>(t);
        // The grid point (global index), plus `t` along the edge's axis.
        let wide = |v: __m256i| _mm256_cvtepi32_pd(_mm256_extracti128_si256::<HIGH>(v));
        let idx = each3(|c| {
            let p = _mm256_add_pd(wide(lanes.p[c]), _mm256_set1_pd(self.offset[c] as f64));
            let along = _mm256_castsi256_pd(_mm256_cvtepi32_epi64(
                _mm256_extracti128_si256::<HIGH>(lanes.along[c]),
            ));
            _mm256_blendv_pd(p, _mm256_add_pd(p, t), along)
        });
        let lin = mat_vec(&self.to_world, idx);
        let o = self.origin.to_array();
        interleave3(each3(|c| _mm256_add_pd(_mm256_set1_pd(o[c]), lin[c])))
    }
}

/// A batch's voxel values and grid points, lane by lane, for [`EdgeMaths::vertices8`].
struct Lanes {
    /// The values at the edges' two ends.
    a: __m256,
    b: __m256,
    /// The central differences at the two ends.
    da: [__m256; 3],
    db: [__m256; 3],
    /// The first grid point (local index) per axis.
    p: [__m256i; 3],
    /// All ones on the edge's axis, zero on the others.
    along: [__m256i; 3],
}
