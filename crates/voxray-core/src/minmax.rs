//! The min/max block grid behind empty-space skipping.
//!
//! Block `b` answers for every sample whose clamped cell corner lies in `[b B, (b + 1) B)` on
//! each axis. Trilinear reads reach one voxel further, so its range covers voxels
//! `[b B, min((b + 1) B, n - 1)]`: any sample taken inside the block lies within its range,
//! which is what makes skipping exact. A block holding a NaN gets the range `(-inf, inf)`.

use rayon::prelude::*;

use crate::volume::{Grid, Voxel, VoxelKind};

/// How many fine blocks (per axis, as a shift) make one coarse block of the two-level walk.
pub const COARSE_SHIFT: u32 = 2;

/// Block side in voxels (a power of two, so a cell maps to its block by a shift).
pub const BLOCK_SHIFT: u32 = 3;
/// Block side in voxels.
pub const BLOCK: usize = 1 << BLOCK_SHIFT;

/// Per-block value range of a grid.
#[derive(Debug, Clone)]
pub struct MinMaxGrid {
    /// Block side as a shift: blocks are `1 << shift` voxels wide.
    pub shift: u32,
    /// Blocks along x, y, z.
    pub blocks: [usize; 3],
    /// The block of the last cell (`n - 2`, at least 0) along each axis.
    pub last: [usize; 3],
    /// `(min, max)` per block, x fastest.
    pub ranges: Vec<(f32, f32)>,
}

impl MinMaxGrid {
    /// Build the block ranges of `grid` (parallel over block slabs; order-independent result).
    pub fn build<T: Voxel>(grid: &Grid<'_, T>) -> Self {
        let d = grid.dims();
        let nb = d.map(|n| n.div_ceil(BLOCK));
        let data = grid.data();
        // Integer voxels: fold the rows of a block row elementwise in the voxel type (this
        // vectorizes), then each block's stretch of the folded row.
        let folded = |bz: usize| {
            let mut out = vec![(f32::INFINITY, f32::NEG_INFINITY); nb[0] * nb[1]];
            let ks = bz * BLOCK..=((bz + 1) * BLOCK).min(d[2] - 1);
            let (mut lo, mut hi) = (vec![data[0]; d[0]], vec![data[0]; d[0]]);
            for by in 0..nb[1] {
                let js = by * BLOCK..=((by + 1) * BLOCK).min(d[1] - 1);
                let mut first = true;
                for k in ks.clone() {
                    for j in js.clone() {
                        let row = &data[(k * d[1] + j) * d[0]..][..d[0]];
                        if first {
                            lo.copy_from_slice(row);
                            hi.copy_from_slice(row);
                            first = false;
                            continue;
                        }
                        for ((l, h), &v) in lo.iter_mut().zip(hi.iter_mut()).zip(row) {
                            *l = if v < *l { v } else { *l };
                            *h = if v > *h { v } else { *h };
                        }
                    }
                }
                for bx in 0..nb[0] {
                    let is = bx * BLOCK..=((bx + 1) * BLOCK).min(d[0] - 1);
                    let l = lo[is.clone()]
                        .iter()
                        .fold(lo[bx * BLOCK], |m, &v| if v < m { v } else { m });
                    let h = hi[is]
                        .iter()
                        .fold(hi[bx * BLOCK], |m, &v| if v > m { v } else { m });
                    out[by * nb[0] + bx] = (l.to_f32(), h.to_f32());
                }
            }
            out
        };
        // Floats: one voxel at a time, so that a NaN can make its blocks unbounded.
        let slab = |bz: usize| {
            let mut out = vec![(f32::INFINITY, f32::NEG_INFINITY); nb[0] * nb[1]];
            let k1 = ((bz + 1) * BLOCK).min(d[2] - 1);
            for k in bz * BLOCK..=k1 {
                for j in 0..d[1] {
                    let row = &data[(k * d[1] + j) * d[0]..][..d[0]];
                    // A voxel on a block face belongs to both blocks that share it.
                    let by_lo = j.saturating_sub(1) / BLOCK;
                    let by_hi = (j / BLOCK).min(nb[1] - 1);
                    for by in by_lo..=by_hi {
                        if j < by * BLOCK || j > (by + 1) * BLOCK {
                            continue;
                        }
                        for bx in 0..nb[0] {
                            let i0 = bx * BLOCK;
                            let i1 = ((bx + 1) * BLOCK).min(d[0] - 1);
                            let (mut lo, mut hi) = out[by * nb[0] + bx];
                            for v in &row[i0..=i1] {
                                let v = v.to_f32();
                                if v.is_nan() {
                                    // Unbounded: every mode then looks inside (a NaN turns
                                    // sums to NaN, while MIP must still see the finite rest).
                                    (lo, hi) = (f32::NEG_INFINITY, f32::INFINITY);
                                }
                                lo = lo.min(v);
                                hi = hi.max(v);
                            }
                            out[by * nb[0] + bx] = (lo, hi);
                        }
                    }
                }
            }
            out
        };
        let ranges = if T::KIND == VoxelKind::F32 {
            (0..nb[2]).into_par_iter().flat_map_iter(slab).collect()
        } else {
            (0..nb[2]).into_par_iter().flat_map_iter(folded).collect()
        };
        let last = d.map(|n| n.saturating_sub(2) >> BLOCK_SHIFT);
        MinMaxGrid {
            shift: BLOCK_SHIFT,
            blocks: nb,
            last,
            ranges,
        }
    }

    /// Blocks `1 << by` times wider on each axis, each with the union of the ranges it covers.
    pub fn coarsen(&self, by: u32) -> Self {
        let nb = self.blocks.map(|n| n.div_ceil(1 << by));
        let mut ranges = vec![(f32::INFINITY, f32::NEG_INFINITY); nb[0] * nb[1] * nb[2]];
        for bz in 0..self.blocks[2] {
            for by_ in 0..self.blocks[1] {
                for bx in 0..self.blocks[0] {
                    let (lo, hi) = self.range([bx, by_, bz]);
                    let c = ((bz >> by) * nb[1] + (by_ >> by)) * nb[0] + (bx >> by);
                    ranges[c] = (ranges[c].0.min(lo), ranges[c].1.max(hi));
                }
            }
        }
        MinMaxGrid {
            shift: self.shift + by,
            blocks: nb,
            last: self.last.map(|l| l >> by),
            ranges,
        }
    }

    /// `(min, max)` of block `(bx, by, bz)`.
    #[inline(always)]
    pub fn range(&self, b: [usize; 3]) -> (f32, f32) {
        self.ranges[(b[2] * self.blocks[1] + b[1]) * self.blocks[0] + b[0]]
    }
}

/// Per trilinear cell, the largest (or smallest) of its eight corners: one read tells whether a
/// sample in the cell can beat a running maximum (minimum). Cells are the sampler's clamped
/// cells, `max(n - 1, 1)` per axis.
#[derive(Debug, Clone)]
pub struct CellBounds<T> {
    /// Cells along x, y, z.
    pub dims: [usize; 3],
    /// The bound of each cell, x fastest.
    pub values: Vec<T>,
}

impl<T: Voxel> CellBounds<T> {
    /// Build the bounds of `grid`: maxima when `max`, else minima (parallel over slices of
    /// cells; the result does not depend on the thread count).
    ///
    /// # Errors
    /// [`crate::Error::Limit`] when the bounds (one voxel a cell) cannot be allocated.
    pub fn build(grid: &Grid<'_, T>, max: bool) -> crate::Result<Self> {
        if max {
            Self::build_as::<true>(grid)
        } else {
            Self::build_as::<false>(grid)
        }
    }

    fn build_as<const MAX: bool>(grid: &Grid<'_, T>) -> crate::Result<Self> {
        #[inline(always)]
        fn pick<T: Voxel, const MAX: bool>(a: T, b: T) -> T {
            if (a > b) == MAX {
                a
            } else {
                b
            }
        }
        let d = grid.dims();
        let c = d.map(|n| n.saturating_sub(1).max(1));
        let data = grid.data();
        let row = |z: usize, y: usize| &data[(z * d[1] + y) * d[0]..][..d[0]];
        let mut values = crate::error::try_vec(c[0] * c[1] * c[2], data[0], "the cell bounds")?;
        values
            .par_chunks_mut(c[0] * c[1])
            .enumerate()
            .for_each(|(k, out)| {
                let (z0, z1) = (k, (k + 1).min(d[2] - 1));
                let mut folded = vec![data[0]; d[0]];
                for j in 0..c[1] {
                    let (y0, y1) = (j, (j + 1).min(d[1] - 1));
                    let (a, b, e, f) = (row(z0, y0), row(z0, y1), row(z1, y0), row(z1, y1));
                    // The four rows of the cell's corners folded, then neighbours along x.
                    for (i, v) in folded.iter_mut().enumerate() {
                        *v = pick::<T, MAX>(pick::<T, MAX>(a[i], b[i]), pick::<T, MAX>(e[i], f[i]));
                    }
                    let o = &mut out[j * c[0]..][..c[0]];
                    if d[0] == 1 {
                        o[0] = folded[0];
                    } else {
                        for (i, v) in o.iter_mut().enumerate() {
                            *v = pick::<T, MAX>(folded[i], folded[i + 1]);
                        }
                    }
                }
            });
        Ok(CellBounds { dims: c, values })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_bounds_are_the_extremes_of_the_eight_corners() {
        let d = [5usize, 4, 3];
        let data: Vec<u16> = (0..60).map(|n| ((n * 37) % 23) as u16).collect();
        let g = Grid::new(&data, d).unwrap();
        for max in [true, false] {
            let cb = CellBounds::build(&g, max).unwrap();
            assert_eq!(cb.dims, [4, 3, 2]);
            for k in 0..2 {
                for j in 0..3 {
                    for i in 0..4 {
                        let corners = [0, 1].iter().flat_map(|&dz| {
                            [0, 1].iter().flat_map(move |&dy| {
                                [0, 1].iter().map(move |&dx| (i + dx, j + dy, k + dz))
                            })
                        });
                        let vals: Vec<u16> = corners.map(|(x, y, z)| g.get(x, y, z)).collect();
                        let want = if max {
                            *vals.iter().max().unwrap()
                        } else {
                            *vals.iter().min().unwrap()
                        };
                        assert_eq!(cb.values[(k * 3 + j) * 4 + i], want);
                    }
                }
            }
        }
        // One-voxel axes fold nothing.
        let one = [7u8, 9];
        let cb = CellBounds::build(&Grid::new(&one, [1, 1, 2]).unwrap(), true).unwrap();
        assert_eq!((cb.dims, cb.values), ([1, 1, 1], vec![9]));
    }

    /// Integer grids take the row-folding path: each block's range is the extreme of the
    /// voxels `[b B, min((b + 1) B, n - 1)]` on every axis, by a direct scan.
    #[test]
    fn integer_ranges_equal_a_direct_scan() {
        fn check<T: Voxel + Ord>(data: &[T], d: [usize; 3]) {
            let g = Grid::new(data, d).unwrap();
            let mm = MinMaxGrid::build(&g);
            for bz in 0..mm.blocks[2] {
                for by in 0..mm.blocks[1] {
                    for bx in 0..mm.blocks[0] {
                        let b = [bx, by, bz];
                        let r = |a: usize| b[a] * BLOCK..=((b[a] + 1) * BLOCK).min(d[a] - 1);
                        let mut vals = Vec::new();
                        for k in r(2) {
                            for j in r(1) {
                                for i in r(0) {
                                    vals.push(g.get(i, j, k));
                                }
                            }
                        }
                        let want = (
                            vals.iter().min().unwrap().to_f32(),
                            vals.iter().max().unwrap().to_f32(),
                        );
                        assert_eq!(mm.range(b), want, "{b:?}");
                    }
                }
            }
        }
        let d = [19usize, 10, 9];
        let n = d[0] * d[1] * d[2];
        let u: Vec<u8> = (0..n).map(|i| ((i * 7919) % 251) as u8).collect();
        let s: Vec<i16> = (0..n).map(|i| ((i * 7919) % 6007) as i16 - 3000).collect();
        check(&u, d);
        check(&s, d);
        check(&u[..8], [8, 1, 1]);
    }

    #[test]
    fn ranges_cover_the_shared_face_voxels() {
        let d = [17usize, 9, 10];
        let data: Vec<f32> = (0..d[0] * d[1] * d[2])
            .map(|n| ((n * 7919) % 1000) as f32)
            .collect();
        let g = Grid::new(&data, d).unwrap();
        let mm = MinMaxGrid::build(&g);
        assert_eq!(mm.blocks, [3, 2, 2]);
        let coarse = mm.coarsen(1);
        assert_eq!(
            (coarse.blocks, coarse.shift, coarse.last),
            ([2, 1, 1], 4, [0, 0, 0])
        );
        let all = mm
            .ranges
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |a, r| {
                (a.0.min(r.0), a.1.max(r.1))
            });
        let (lo0, hi0) = coarse.range([0, 0, 0]);
        let (lo1, hi1) = coarse.range([1, 0, 0]);
        assert_eq!((lo0.min(lo1), hi0.max(hi1)), all);
        assert_eq!(
            coarse.range([0, 0, 0]).1,
            mm.range([0, 0, 0])
                .1
                .max(mm.range([1, 0, 0]).1)
                .max(mm.range([0, 1, 0]).1)
                .max(mm.range([1, 1, 1]).1)
                .max(mm.range([0, 0, 1]).1)
                .max(mm.range([1, 1, 0]).1)
                .max(mm.range([0, 1, 1]).1)
                .max(mm.range([1, 0, 1]).1)
        );
        for bz in 0..2 {
            for by in 0..2 {
                for bx in 0..3 {
                    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
                    for k in bz * 8..=((bz + 1) * 8).min(d[2] - 1) {
                        for j in by * 8..=((by + 1) * 8).min(d[1] - 1) {
                            for i in bx * 8..=((bx + 1) * 8).min(d[0] - 1) {
                                lo = lo.min(g.get(i, j, k));
                                hi = hi.max(g.get(i, j, k));
                            }
                        }
                    }
                    assert_eq!(mm.range([bx, by, bz]), (lo, hi), "block {bx} {by} {bz}");
                }
            }
        }
    }
}
