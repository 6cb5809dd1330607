//! Four edge vertices of one grid row at once, in f64 AVX2 lanes: position and normal by the
//! same operations in the same order as the one-vertex code of marching cubes (no fused
//! multiply-adds), so the mesh is the same to the bit whichever path made a vertex.

use std::arch::x86_64::*;

use glam::{DMat3, DVec3};

use crate::volume::Voxel;

/// Vertices per call.
pub(crate) const LANES: usize = 4;

/// A vertex's world position and unit normal.
pub(crate) type EdgeVertex = ([f64; 3], [f32; 3]);

/// What the vertex maths needs from the marching-cubes context.
pub(crate) struct EdgeMaths<'a, T> {
    pub data: &'a [T],
    pub dims: [usize; 3],
    pub level: f32,
    /// Global index of local voxel `(0, 0, 0)`.
    pub offset: [usize; 3],
    pub origin: DVec3,
    pub to_world: DMat3,
    pub grad_to_world: DMat3,
}

#[inline]
#[target_feature(enable = "avx2")]
fn load(x: &[f64; LANES]) -> __m256d {
    // SAFETY: `x` holds four f64.
    unsafe { _mm256_loadu_pd(x.as_ptr()) }
}

/// `m * v` as glam computes it: `x_axis * v.x + y_axis * v.y + z_axis * v.z`, per component.
#[inline]
#[target_feature(enable = "avx2")]
fn mat_vec(m: &DMat3, v: [__m256d; 3]) -> [__m256d; 3] {
    let c = m.to_cols_array();
    [0, 1, 2].map(|i| {
        let s = _mm256_set1_pd;
        let r = _mm256_mul_pd(s(c[i]), v[0]);
        let r = _mm256_add_pd(r, _mm256_mul_pd(s(c[3 + i]), v[1]));
        _mm256_add_pd(r, _mm256_mul_pd(s(c[6 + i]), v[2]))
    })
}

impl<T: Voxel> EdgeMaths<'_, T> {
    /// Whether the edge from `p` along `axis` has both neighbours on every axis at both ends
    /// (the vertices [`Self::vertices4`] takes).
    #[inline]
    pub(crate) fn interior(&self, p: [usize; 3], axis: usize) -> bool {
        let [nx, ny, nz] = self.dims;
        let q = [0, 1, 2].map(|a| p[a] + (a == axis) as usize);
        p[0] > 0 && p[1] > 0 && p[2] > 0 && q[0] + 1 < nx && q[1] + 1 < ny && q[2] + 1 < nz
    }

    /// Position and unit normal of the vertices on the edges from `(xs[l], j, k)` along
    /// `axis`, every one [`Self::interior`], into `out`.
    ///
    /// # Safety
    /// AVX2 must be available.
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn vertices4(
        &self,
        xs: [usize; LANES],
        (j, k): (usize, usize),
        axis: usize,
        out: &mut [EdgeVertex; LANES],
    ) {
        let [nx, ny, _] = self.dims;
        let stride = [1, nx, nx * ny];
        let v = |i: usize| self.data[i].to_f32() as f64;
        let (mut a, mut b) = ([0f64; LANES], [0f64; LANES]);
        let (mut da, mut db) = ([[0f64; LANES]; 3], [[0f64; LANES]; 3]);
        let mut ix = [0f64; LANES];
        for (l, &x) in xs.iter().enumerate() {
            let at = x + j * stride[1] + k * stride[2];
            let at_q = at + stride[axis];
            (a[l], b[l]) = (v(at), v(at_q));
            for c in 0..3 {
                da[c][l] = v(at + stride[c]) - v(at - stride[c]);
                db[c][l] = v(at_q + stride[c]) - v(at_q - stride[c]);
            }
            ix[l] = (x + self.offset[0]) as f64;
        }
        let (zero, one) = (_mm256_setzero_pd(), _mm256_set1_pd(1.0));
        let (a, b) = (load(&a), load(&b));
        let t = _mm256_div_pd(
            _mm256_sub_pd(_mm256_set1_pd(self.level as f64), a),
            _mm256_sub_pd(b, a),
        );
        // `t.clamp(0, 1)`: maxpd and minpd return their second operand unless the comparison
        // holds, which keeps a -0 as the clamp does.
        let t = _mm256_min_pd(_mm256_max_pd(zero, t), one);
        let mut idx = [
            load(&ix),
            _mm256_set1_pd((j + self.offset[1]) as f64),
            _mm256_set1_pd((k + self.offset[2]) as f64),
        ];
        idx[axis] = _mm256_add_pd(idx[axis], t);
        let lin = mat_vec(&self.to_world, idx);
        let o = self.origin.to_array();
        let pos = [0, 1, 2].map(|i| _mm256_add_pd(_mm256_set1_pd(o[i]), lin[i]));
        // (da (1 - t) + db t) / 2, then to world units.
        let u = _mm256_sub_pd(one, t);
        let g = [0, 1, 2].map(|c| {
            let s = _mm256_add_pd(
                _mm256_mul_pd(load(&da[c]), u),
                _mm256_mul_pd(load(&db[c]), t),
            );
            _mm256_mul_pd(s, _mm256_set1_pd(0.5))
        });
        let g = mat_vec(&self.grad_to_world, g);
        let len2 = _mm256_add_pd(
            _mm256_add_pd(_mm256_mul_pd(g[0], g[0]), _mm256_mul_pd(g[1], g[1])),
            _mm256_mul_pd(g[2], g[2]),
        );
        let r = _mm256_div_pd(_mm256_set1_pd(-1.0), _mm256_sqrt_pd(len2));
        let lit = _mm256_cmp_pd::<_CMP_GT_OQ>(len2, zero);
        let mut p = [[0f64; LANES]; 3];
        let mut n = [[0f32; LANES]; 3];
        for c in 0..3 {
            // SAFETY: the rows hold four f64 and four f32.
            unsafe {
                _mm256_storeu_pd(p[c].as_mut_ptr(), pos[c]);
                let nc = _mm256_and_pd(lit, _mm256_mul_pd(g[c], r));
                _mm_storeu_ps(n[c].as_mut_ptr(), _mm256_cvtpd_ps(nc));
            }
        }
        for (l, slot) in out.iter_mut().enumerate() {
            *slot = ([p[0][l], p[1][l], p[2][l]], [n[0][l], n[1][l], n[2][l]]);
        }
    }
}
