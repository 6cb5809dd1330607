//! Reading the field between voxel centres: nearest and trilinear, clamp to edge.

use crate::exec::Kernels;
use crate::volume::{Grid, Voxel};

#[cfg(all(target_arch = "x86_64", feature = "simd"))]
pub(crate) mod avx2;

/// Nearest-centre or trilinear interpolation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interpolation {
    /// The value of the nearest voxel centre (ties round up).
    Nearest,
    /// Trilinear interpolation between the eight surrounding centres.
    Trilinear,
}

/// Samples a grid at continuous index positions (`f32`, x fastest).
///
/// Positions outside `[0, n - 1]` are clamped onto it first, which is exactly clamp-to-edge
/// sampling, and the lower cell corner is kept at most `n - 2`, so every read stays in bounds
/// without a branch (an axis of one voxel reads the same voxel twice).
#[derive(Debug, Clone, Copy)]
pub struct Sampler<'a, T> {
    data: &'a [T],
    offset: [f32; 3],
    hi: [f32; 3],
    max_cell_i: [u32; 3],
    stride: [usize; 3],
    next: [usize; 3],
}

impl<'a, T: Voxel> Sampler<'a, T> {
    /// A sampler over `grid`.
    pub fn new(grid: &Grid<'a, T>) -> Self {
        Self::with_offset(grid, [0; 3])
    }

    /// A sampler over `grid` whose voxel `(0, 0, 0)` sits at index `offset` of a larger grid;
    /// positions are given in that grid's index space.
    ///
    /// The offset is subtracted from each position first, exactly (an integer taken from an
    /// `f32` below 2^24 leaves a multiple of its ulp), so a brick reads the same value at the
    /// same global position as the whole volume does, to the bit.
    pub fn with_offset(grid: &Grid<'a, T>, offset: [usize; 3]) -> Self {
        let d = grid.dims();
        let stride = [1, d[0], d[0] * d[1]];
        Sampler {
            data: grid.data(),
            offset: offset.map(|o| o as f32),
            hi: d.map(|n| (n - 1) as f32),
            max_cell_i: d.map(|n| n.saturating_sub(2) as u32),
            stride,
            next: [0, 1, 2].map(|a| if d[a] > 1 { stride[a] } else { 0 }),
        }
    }

    /// A sampler over `padded`, the [`crate::prepared::Padded`] copy of a whole grid, in the
    /// grid's index space (its voxel `(0, 0, 0)` sits at `-pad`). Positions shift by `pad`
    /// in `f32`, so values may differ from the grid's sampler in the last bits.
    pub(crate) fn padded(padded: &Grid<'a, T>, pad: usize) -> Self {
        let mut s = Self::with_offset(padded, [0; 3]);
        s.offset = [-(pad as f32); 3];
        s
    }

    #[inline(always)]
    fn raw(&self, idx: usize) -> T {
        debug_assert!(idx < self.data.len());
        // SAFETY: as for `at`.
        unsafe { *self.data.get_unchecked(idx) }
    }

    #[inline(always)]
    fn at(&self, idx: usize) -> f32 {
        debug_assert!(idx < self.data.len());
        // SAFETY: every caller builds `idx` from cell corners clamped to `[0, n - 2]` (or
        // `[0, n - 1]` for nearest) plus `next`, which is zero on one-voxel axes, so
        // `idx <= (nx-1) + (ny-1)*nx + (nz-1)*nx*ny = len - 1`. `Grid::new` checked `len`.
        // Exercised by `sampling::tests::edges_and_outside_clamp` and every render test.
        unsafe { self.data.get_unchecked(idx).to_f32() }
    }

    /// Along axis `a`: the clamped lower cell corner of coordinate `x` and the fraction
    /// beyond it. Written with plain comparisons so that it compiles to bare `minss`/`maxss`
    /// (a NaN lands on 0).
    #[inline(always)]
    fn axis(&self, a: usize, x: f32) -> (usize, f32) {
        let q = x - self.offset[a];
        let q = if q > 0.0 { q } else { 0.0 };
        let q = if q < self.hi[a] { q } else { self.hi[a] };
        let c = to_index(q).min(self.max_cell_i[a]);
        (c as usize, q - c as f32)
    }

    /// The clamped lower cell corner of `p`: the voxel block that [`Self::trilinear`] reads
    /// starts here, and [`Self::nearest`] reads this corner or the next.
    #[inline(always)]
    pub fn cell(&self, p: [f32; 3]) -> [usize; 3] {
        [
            self.axis(0, p[0]).0,
            self.axis(1, p[1]).0,
            self.axis(2, p[2]).0,
        ]
    }

    /// Where the grid's voxel `(0, 0, 0)` sits in the index space of positions.
    #[inline]
    pub fn offset(&self) -> [f32; 3] {
        self.offset
    }

    /// `[nx, ny, nz]` less two (at least 0): the largest clamped cell corner.
    #[inline]
    pub fn max_cell(&self) -> [usize; 3] {
        self.max_cell_i.map(|c| c as usize)
    }

    /// Trilinear value at `p`.
    #[inline(always)]
    pub fn trilinear(&self, p: [f32; 3]) -> f32 {
        let (_, f, base) = self.locate(p);
        self.trilinear_in(base, f)
    }

    /// The eight voxels of the cell whose first voxel is `base`, x fastest: `(0,0,0)`,
    /// `(1,0,0)`, `(0,1,0)`, `(1,1,0)`, then the same at z + 1.
    #[inline(always)]
    fn corners(&self, base: usize) -> [T; 8] {
        let [nx, ny, nz] = self.next;
        [0, nx, ny, nx + ny, nz, nx + nz, ny + nz, nx + ny + nz].map(|o| self.raw(base + o))
    }

    /// Central differences of the trilinear field over one voxel, `f(p + e_a / 2) - f(p - e_a /
    /// 2)` per axis `a` (index units).
    ///
    /// Away from the faces the two samples of an axis lie exactly one voxel apart with the same
    /// fractions, so they share their middle voxels: 36 reads instead of 48. Near a face, where
    /// clamping decides, it takes the six samples one by one.
    #[inline(always)]
    pub fn central_difference(&self, p: [f32; 3]) -> [f32; 3] {
        let q = [0, 1, 2].map(|a| p[a] - self.offset[a]);
        let interior = (0..3).all(|a| q[a] >= 0.5 && q[a] < self.hi[a] - 0.5);
        if !interior {
            return [0, 1, 2].map(|a| {
                let (mut lo, mut hi) = (p, p);
                lo[a] -= 0.5;
                hi[a] += 0.5;
                self.trilinear(hi) - self.trilinear(lo)
            });
        }
        let cells = [self.axis(0, p[0]), self.axis(1, p[1]), self.axis(2, p[2])];
        [
            self.difference_along(0, q[0], &cells),
            self.difference_along(1, q[1], &cells),
            self.difference_along(2, q[2], &cells),
        ]
    }

    /// One axis of [`Self::central_difference`] in the interior: `q` is the position along
    /// axis `a` (offset removed), `cells` the cells and fractions of the point on every axis.
    #[inline(always)]
    fn difference_along(&self, a: usize, q: f32, cells: &[(usize, f32); 3]) -> f32 {
        let (u, v) = ((a + 1) % 3, (a + 2) % 3);
        let lo = q - 0.5;
        let c = to_index(lo);
        let t = lo - c as f32;
        let mut corner = [0usize; 3];
        corner[a] = c as usize;
        corner[u] = cells[u].0;
        corner[v] = cells[v].0;
        let base = corner[0] + corner[1] * self.stride[1] + corner[2] * self.stride[2];
        let (sa, nu, nv) = (self.stride[a], self.next[u], self.next[v]);
        let diff = |b: usize| {
            let (v0, v1, v2) = (self.at(b), self.at(b + sa), self.at(b + 2 * sa));
            lerp(v1 - v0, v2 - v1, t)
        };
        let (d00, d10) = (diff(base), diff(base + nu));
        let (d01, d11) = (diff(base + nv), diff(base + nu + nv));
        let (fu, fv) = (cells[u].1, cells[v].1);
        lerp(lerp(d00, d10, fu), lerp(d01, d11, fu), fv)
    }

    /// The clamped cell of `p`, the fractions within it, and the index of its first voxel.
    #[inline(always)]
    pub fn locate(&self, p: [f32; 3]) -> ([usize; 3], [f32; 3], usize) {
        let (cx, fx) = self.axis(0, p[0]);
        let (cy, fy) = self.axis(1, p[1]);
        let (cz, fz) = self.axis(2, p[2]);
        (
            [cx, cy, cz],
            [fx, fy, fz],
            cx + cy * self.stride[1] + cz * self.stride[2],
        )
    }

    /// Trilinear value in the cell whose first voxel is `base`, at fractions `f`.
    #[inline(always)]
    pub fn trilinear_in(&self, base: usize, f: [f32; 3]) -> f32 {
        blend(self.corners(base).map(T::to_f32), f)
    }

    /// Trilinear value at `p` if it can exceed `best` (MIP, `MAX`) or fall below it (MinIP).
    ///
    /// A trilinear value lies between the smallest and largest of its eight corners (each lerp
    /// with a weight in `[0, 1]` stays between its ends, also after rounding), so when no
    /// corner beats `best` the interpolation is skipped: the answer cannot change.
    #[inline(always)]
    ///
    /// With `ties`, a value equal to `best` counts too (for samples earlier than the holder).
    pub fn trilinear_beyond<const MAX: bool>(
        &self,
        p: [f32; 3],
        best: f32,
        ties: bool,
    ) -> Option<f32> {
        let (_, f, base) = self.locate(p);
        let r = self.corners(base);
        // The bound in the voxel type itself: one conversion instead of eight when it fails.
        let pick = |a: T, b: T| {
            if MAX {
                if a > b {
                    a
                } else {
                    b
                }
            } else if a < b {
                a
            } else {
                b
            }
        };
        let bound = pick(
            pick(pick(r[0], r[1]), pick(r[2], r[3])),
            pick(pick(r[4], r[5]), pick(r[6], r[7])),
        );
        let bound = bound.to_f32();
        let beyond = if MAX { bound > best } else { bound < best };
        if !(beyond || ties && bound == best) {
            return None;
        }
        Some(blend(r.map(T::to_f32), f))
    }

    /// Value of the nearest voxel centre to `p`.
    #[inline(always)]
    pub fn nearest(&self, p: [f32; 3]) -> f32 {
        let mut idx = 0usize;
        for a in 0..3 {
            let q = p[a] - self.offset[a] + 0.5;
            let q = if q > 0.0 { q } else { 0.0 };
            let q = if q < self.hi[a] { q } else { self.hi[a] };
            idx += to_index(q) as usize * self.stride[a];
        }
        self.at(idx)
    }

    /// The indicator of `value` (1 where a voxel equals it, else 0) over the `N x N x N`
    /// voxels from voxel `lo` on (index space, as positions are given), each axis clamped into
    /// the grid as [`Self::nearest`] clamps: `out[(z * N + y) * N + x]`. The same values as
    /// `nearest` at those whole positions, by integer indices alone.
    pub(crate) fn indicator_block<const N: usize>(
        &self,
        lo: [i64; 3],
        value: f32,
        out: &mut [f32],
    ) {
        debug_assert_eq!(out.len(), N * N * N);
        let at = |a: usize| -> [usize; N] {
            let last = self.hi[a] as i64;
            let first = lo[a] - self.offset[a] as i64;
            std::array::from_fn(|k| (first + k as i64).clamp(0, last) as usize * self.stride[a])
        };
        let (xs, ys, zs) = (at(0), at(1), at(2));
        let mut n = 0;
        for z in zs {
            for y in ys {
                for x in xs {
                    out[n] = (self.at(x + y + z) == value) as u8 as f32;
                    n += 1;
                }
            }
        }
    }

    /// Whether renders with `interpolation` may take samples through the vector kernels:
    /// trilinear, `kernels` allow AVX2 and the CPU has it, over a grid they can index.
    pub(crate) fn vector_kernels(&self, interpolation: Interpolation, kernels: Kernels) -> bool {
        #[cfg(all(target_arch = "x86_64", feature = "simd"))]
        {
            interpolation == Interpolation::Trilinear && kernels.avx2() && self.gatherable()
        }
        #[cfg(not(all(target_arch = "x86_64", feature = "simd")))]
        {
            let _ = (interpolation, kernels);
            false
        }
    }

    /// Value at `p` by `interpolation`.
    #[inline(always)]
    pub fn sample(&self, p: [f32; 3], interpolation: Interpolation) -> f32 {
        match interpolation {
            Interpolation::Nearest => self.nearest(p),
            Interpolation::Trilinear => self.trilinear(p),
        }
    }
}

/// `a + (b - a) t`: the one interpolation every trilinear value and difference is built of
/// (the vector kernels do the same operations in the same order, so their lanes equal it).
#[inline(always)]
pub(crate) fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + (b - a) * t
}

/// The trilinear blend of a cell's eight corners (in [`Sampler::corners`]' order) at
/// fractions `f`: along x, then y, then z.
#[inline(always)]
fn blend(v: [f32; 8], [fx, fy, fz]: [f32; 3]) -> f32 {
    let x00 = lerp(v[0], v[1], fx);
    let x10 = lerp(v[2], v[3], fx);
    let x01 = lerp(v[4], v[5], fx);
    let x11 = lerp(v[6], v[7], fx);
    lerp(lerp(x00, x10, fy), lerp(x01, x11, fy), fz)
}

/// `floor(q)` for a `q` already clamped into `[0, n - 1]`.
#[inline(always)]
pub(crate) fn to_index(q: f32) -> u32 {
    debug_assert!((0.0..=crate::volume::MAX_AXIS_VOXELS as f32).contains(&q));
    // SAFETY: callers clamp q with `if q > 0 { q } else { 0 }` (a NaN fails the test and
    // becomes 0) and then to at most `hi <= MAX_AXIS_VOXELS < i32::MAX`, so q is finite and
    // in range for i32; truncation equals floor for non-negative values. A signed conversion
    // is one instruction on x86-64 (an unsigned one is several). Exercised by every sampling
    // and render test.
    unsafe { q.to_int_unchecked::<i32>() as u32 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trilinear_reproduces_a_linear_field() {
        let dims = [4, 3, 5];
        let f = |i: f32, j: f32, k: f32| 1.0 + 2.0 * i - 3.0 * j + 0.5 * k;
        let mut data = Vec::new();
        for k in 0..5 {
            for j in 0..3 {
                for i in 0..4 {
                    data.push(f(i as f32, j as f32, k as f32));
                }
            }
        }
        let g = Grid::new(&data, dims).unwrap();
        let s = Sampler::new(&g);
        for p in [
            [0.25, 0.5, 0.75],
            [2.9, 1.99, 3.5],
            [3.0, 2.0, 4.0],
            [0.0, 0.0, 0.0],
        ] {
            let want = f(p[0], p[1], p[2]);
            assert!((s.trilinear(p) - want).abs() < 1e-5, "{p:?}");
        }
    }

    #[test]
    fn central_difference_equals_two_samples_per_axis() {
        let dims = [7usize, 6, 5];
        let data: Vec<f32> = (0..7 * 6 * 5)
            .map(|i| ((i * 37) % 11) as f32 + 0.1 * i as f32)
            .collect();
        let g = Grid::new(&data, dims).unwrap();
        let s = Sampler::new(&g);
        let mut seed = 1u32;
        let mut rnd = |hi: f32| {
            seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12345);
            (seed >> 8) as f32 / (1 << 24) as f32 * (hi + 2.0) - 1.0
        };
        for _ in 0..2000 {
            let p = [rnd(6.0), rnd(5.0), rnd(4.0)];
            let got = s.central_difference(p);
            for a in 0..3 {
                let (mut lo, mut hi) = (p, p);
                lo[a] -= 0.5;
                hi[a] += 0.5;
                let want = s.trilinear(hi) - s.trilinear(lo);
                assert!(
                    (got[a] - want).abs() < 1e-4,
                    "{p:?} axis {a}: {} vs {want}",
                    got[a]
                );
            }
        }
    }

    #[test]
    fn edges_and_outside_clamp() {
        let data = [1u8, 2, 3, 4, 5, 6, 7, 8];
        let g = Grid::new(&data, [2, 2, 2]).unwrap();
        let s = Sampler::new(&g);
        assert_eq!(s.trilinear([-0.5, -0.5, -0.5]), 1.0);
        assert_eq!(s.trilinear([1.5, 1.5, 1.5]), 8.0);
        assert_eq!(s.trilinear([1.0, 1.0, 1.0]), 8.0);
        assert_eq!(s.nearest([1.49, -3.0, 0.51]), 6.0);
        // One-voxel axes.
        let one = [7i16];
        let g = Grid::new(&one, [1, 1, 1]).unwrap();
        let s = Sampler::new(&g);
        assert_eq!(s.trilinear([0.4, -0.5, 0.5]), 7.0);
        assert_eq!(s.nearest([0.4, -0.5, 0.5]), 7.0);
    }
}
