//! The min/max brick grid behind empty-space skipping.
//!
//! Brick `b` answers for every sample whose clamped cell corner lies in `[b B, (b + 1) B)` on
//! each axis. Trilinear reads reach one voxel further, so its range covers voxels
//! `[b B, min((b + 1) B, n - 1)]`: any sample taken inside the brick lies within its range,
//! which is what makes skipping exact. A brick holding a NaN gets the range `(-inf, inf)`.

use rayon::prelude::*;

use crate::volume::{Grid, Voxel};

/// How many fine bricks (per axis, as a shift) make one coarse brick of the two-level walk.
pub const COARSE_SHIFT: u32 = 2;

/// Brick side in voxels (a power of two, so a cell maps to its brick by a shift).
pub const BRICK_SHIFT: u32 = 3;
/// Brick side in voxels.
pub const BRICK: usize = 1 << BRICK_SHIFT;

/// Per-brick value range of a grid.
#[derive(Debug, Clone)]
pub struct MinMaxGrid {
    /// Brick side as a shift: bricks are `1 << shift` voxels wide.
    pub shift: u32,
    /// Bricks along x, y, z.
    pub bricks: [usize; 3],
    /// The brick of the last cell (`n - 2`, at least 0) along each axis.
    pub last: [usize; 3],
    /// `(min, max)` per brick, x fastest.
    pub ranges: Vec<(f32, f32)>,
}

impl MinMaxGrid {
    /// Build the brick ranges of `grid` (parallel over brick slabs; order-independent result).
    pub fn build<T: Voxel>(grid: &Grid<'_, T>) -> Self {
        let d = grid.dims();
        let nb = d.map(|n| n.div_ceil(BRICK));
        let data = grid.data();
        let slab = |bz: usize| {
            let mut out = vec![(f32::INFINITY, f32::NEG_INFINITY); nb[0] * nb[1]];
            let k1 = ((bz + 1) * BRICK).min(d[2] - 1);
            for k in bz * BRICK..=k1 {
                for j in 0..d[1] {
                    let row = &data[(k * d[1] + j) * d[0]..][..d[0]];
                    // A voxel on a brick face belongs to both bricks that share it.
                    let by_lo = j.saturating_sub(1) / BRICK;
                    let by_hi = (j / BRICK).min(nb[1] - 1);
                    for by in by_lo..=by_hi {
                        if j < by * BRICK || j > (by + 1) * BRICK {
                            continue;
                        }
                        for bx in 0..nb[0] {
                            let i0 = bx * BRICK;
                            let i1 = ((bx + 1) * BRICK).min(d[0] - 1);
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
        let ranges = (0..nb[2]).into_par_iter().flat_map_iter(slab).collect();
        let last = d.map(|n| n.saturating_sub(2) >> BRICK_SHIFT);
        MinMaxGrid {
            shift: BRICK_SHIFT,
            bricks: nb,
            last,
            ranges,
        }
    }

    /// Bricks `1 << by` times wider on each axis, each with the union of the ranges it covers.
    pub fn coarsen(&self, by: u32) -> Self {
        let nb = self.bricks.map(|n| n.div_ceil(1 << by));
        let mut ranges = vec![(f32::INFINITY, f32::NEG_INFINITY); nb[0] * nb[1] * nb[2]];
        for bz in 0..self.bricks[2] {
            for by_ in 0..self.bricks[1] {
                for bx in 0..self.bricks[0] {
                    let (lo, hi) = self.range([bx, by_, bz]);
                    let c = ((bz >> by) * nb[1] + (by_ >> by)) * nb[0] + (bx >> by);
                    ranges[c] = (ranges[c].0.min(lo), ranges[c].1.max(hi));
                }
            }
        }
        MinMaxGrid {
            shift: self.shift + by,
            bricks: nb,
            last: self.last.map(|l| l >> by),
            ranges,
        }
    }

    /// `(min, max)` of brick `(bx, by, bz)`.
    #[inline(always)]
    pub fn range(&self, b: [usize; 3]) -> (f32, f32) {
        self.ranges[(b[2] * self.bricks[1] + b[1]) * self.bricks[0] + b[0]]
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
    /// Build the bounds of `grid`: maxima when `max`, else minima (three separable passes).
    pub fn build(grid: &Grid<'_, T>, max: bool) -> Self {
        let d = grid.dims();
        let c = d.map(|n| n.saturating_sub(1).max(1));
        let pick = |a: T, b: T| if (a > b) == max { a } else { b };
        let data = grid.data();
        // Along x, then y, then z: each pass folds a voxel with its +1 neighbour.
        let mut a: Vec<T> = Vec::with_capacity(c[0] * d[1] * d[2]);
        for row in data.chunks_exact(d[0]) {
            if d[0] == 1 {
                a.push(row[0]);
            } else {
                a.extend(row.windows(2).map(|w| pick(w[0], w[1])));
            }
        }
        let fold = |src: &[T], n_slow: usize, n_axis: usize, inner: usize| -> Vec<T> {
            let cells = n_axis.saturating_sub(1).max(1);
            let mut out = Vec::with_capacity(n_slow * cells * inner);
            for s in 0..n_slow {
                let block = &src[s * n_axis * inner..(s + 1) * n_axis * inner];
                for k in 0..cells {
                    let lo = &block[k * inner..(k + 1) * inner];
                    let hi = &block[(k + 1).min(n_axis - 1) * inner..][..inner];
                    out.extend(lo.iter().zip(hi).map(|(&x, &y)| pick(x, y)));
                }
            }
            out
        };
        let b = fold(&a, d[2], d[1], c[0]);
        let values = fold(&b, 1, d[2], c[0] * c[1]);
        CellBounds { dims: c, values }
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
            let cb = CellBounds::build(&g, max);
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
        let cb = CellBounds::build(&Grid::new(&one, [1, 1, 2]).unwrap(), true);
        assert_eq!((cb.dims, cb.values), ([1, 1, 1], vec![9]));
    }

    #[test]
    fn ranges_cover_the_shared_face_voxels() {
        let d = [17usize, 9, 10];
        let data: Vec<f32> = (0..d[0] * d[1] * d[2])
            .map(|n| ((n * 7919) % 1000) as f32)
            .collect();
        let g = Grid::new(&data, d).unwrap();
        let mm = MinMaxGrid::build(&g);
        assert_eq!(mm.bricks, [3, 2, 2]);
        let coarse = mm.coarsen(1);
        assert_eq!(
            (coarse.bricks, coarse.shift, coarse.last),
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
                    assert_eq!(mm.range([bx, by, bz]), (lo, hi), "brick {bx} {by} {bz}");
                }
            }
        }
    }
}
