//! What every render of one volume can share: the structures that depend on its voxels
//! alone, not on the camera, the mode or the transfer function.
//!
//! Empty-space skipping reads a min/max block grid of the volume (see [`crate::minmax`]).
//! Building it reads every voxel, which costs as much as a light render. A [`Prepared`] attached to
//! a [`Volume`](crate::Volume) builds it on the first render that skips and keeps it for the
//! next, as VTK's mappers keep theirs until the data are marked modified.
//!
//! DVR of a `u8` volume also reads an edge-padded copy of it ([`Padded`]), so that no sample
//! near a face needs the clamped kernels; it costs the volume's size again, as VTK's cached
//! normals cost three bytes a voxel.
//!
//! MIP and MinIP keep the bound of each trilinear cell ([`CellBounds`]), one voxel's size a
//! cell, for the mode they render.
//!
//! Each structure is built with no lock held (`get_or_build`): a render that finds one
//! missing builds it on its own pool and never waits for another render's build. Waiting
//! inside a rayon job is what deadlocks: a worker waiting on a join runs other jobs meanwhile,
//! and one of them may be a tile of a second render that waits on the same structure, which the
//! first worker's own stack is building. Two first renders at once may both build; the first
//! kept wins and the other copy is dropped.
//!
//! Nothing here can see the voxels change: the owner of a `Prepared` must drop it (or make a
//! new one) whenever the voxels it was built from are written. The Python `Volume` drops its
//! own in `Volume.modified()`.

use std::any::Any;
use std::sync::OnceLock;

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::minmax::{CellBounds, MinMaxGrid, COARSE_SHIFT};
use crate::volume::{Grid, Voxel, VoxelKind};

/// The two levels of the skipping walk: blocks of [`crate::minmax::BLOCK`] voxels and the
/// coarse blocks that group `2^COARSE_SHIFT` of them per axis.
#[derive(Debug, Clone)]
pub struct BlockLevels {
    /// The fine blocks.
    pub fine: MinMaxGrid,
    /// The coarse blocks, each the union of the fine ones it covers.
    pub coarse: MinMaxGrid,
}

impl BlockLevels {
    /// Both levels of `grid`.
    pub fn build<T: Voxel>(grid: &Grid<'_, T>) -> Self {
        let fine = MinMaxGrid::build(grid);
        let coarse = fine.coarsen(COARSE_SHIFT);
        BlockLevels { fine, coarse }
    }

    /// `(fine, coarse)`, as the walks take them.
    pub fn pair(&self) -> (&MinMaxGrid, &MinMaxGrid) {
        (&self.fine, &self.coarse)
    }
}

/// The grid a [`Prepared`] was first used with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Shape {
    dims: [usize; 3],
    kind: VoxelKind,
}

/// A structure built for one grid: its shape, the type-erased value and its size in bytes.
type Kept = (Shape, Box<dyn Any + Send + Sync>, usize);

/// Per-volume structures, each built on first use and kept (safe to share between threads:
/// two renders that need one at once build it once).
///
/// A `Prepared` belongs to the first grid it is used with; using it with a grid of other
/// dimensions or voxel type is an error. It cannot tell whether that grid's voxels changed
/// since: see the module documentation.
///
/// ```
/// use voxray_core::{render, AnyVolume, Camera, Geometry, Grid, Mode, Prepared, RenderSettings, Volume};
///
/// let data = vec![1u8; 16 * 16 * 16];
/// let prepared = Prepared::new();
/// let grid = Grid::new(&data, [16, 16, 16]).unwrap();
/// let volume = AnyVolume::U8(Volume::new(grid, Geometry::default()).with_prepared(&prepared));
/// let settings = RenderSettings { mode: Mode::Mip, ..Default::default() };
/// let first = render(&volume, &Camera::orbit(30.0, 20.0, 32, 32), &settings).unwrap();
/// assert!(prepared.is_built());
/// // The second render reuses the blocks and gives the same picture.
/// let second = render(&volume, &Camera::orbit(30.0, 20.0, 32, 32), &settings).unwrap();
/// assert_eq!(first.values, second.values);
/// ```
#[derive(Default)]
pub struct Prepared {
    blocks: OnceLock<(Shape, BlockLevels)>,
    /// A `Vec<T>` of the grid's voxels, padded (see [`Padded`]), and its size in bytes.
    padded: OnceLock<Kept>,
    /// The `CellBounds<T>` of the grid's minima (MinIP) and maxima (MIP), and their bytes.
    cells: [OnceLock<Kept>; 2],
}

impl std::fmt::Debug for Prepared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Prepared")
            .field("blocks", &self.blocks.get().map(|b| b.0))
            .field("padded", &self.padded.get().map(|p| p.0))
            .field(
                "cells",
                &self.cells.each_ref().map(|c| c.get().map(|c| c.0)),
            )
            .finish()
    }
}

/// Voxels a [`Padded`] copy adds before and after each axis.
pub const PAD: usize = 2;

/// A grid's voxels with [`PAD`] more on each side of each axis, each a copy of the nearest
/// voxel of the grid: the unclamped trilinear field of the copy, within `PAD - 1/2` voxels
/// of the grid's box, is the clamped field of the grid, and its central differences reach
/// their voxels without clamps.
pub struct Padded;

impl Padded {
    /// The padded voxels of `grid` (dims `n + 2 PAD`), slices in parallel; an
    /// [`Error::Limit`] when they cannot be allocated.
    pub fn build<T: Voxel>(grid: &Grid<'_, T>) -> Result<Vec<T>> {
        let [nx, ny, nz] = grid.dims();
        let [px, py, pz] = [nx + 2 * PAD, ny + 2 * PAD, nz + 2 * PAD];
        let src = grid.data();
        let clamp = |i: usize, n: usize| i.saturating_sub(PAD).min(n - 1);
        let mut out = crate::error::try_vec(px * py * pz, src[0], "the padded copy")?;
        out.par_chunks_mut(px * py)
            .enumerate()
            .for_each(|(z, slice)| {
                let sz = clamp(z, nz);
                for (y, row) in slice.chunks_mut(px).enumerate() {
                    let line = &src[(sz * ny + clamp(y, ny)) * nx..][..nx];
                    row[PAD..PAD + nx].copy_from_slice(line);
                    let (first, last) = (line[0], line[nx - 1]);
                    row[..PAD].fill(first);
                    row[PAD + nx..].fill(last);
                }
            });
        Ok(out)
    }
}

impl Prepared {
    /// An empty cache, bound to a grid on first use.
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether the min/max blocks have been built.
    pub fn is_built(&self) -> bool {
        self.blocks.get().is_some()
    }

    /// Bytes held by what has been built so far: the blocks, the padded copy and the cell
    /// bounds of each kind.
    pub fn kept_bytes(&self) -> usize {
        let range = std::mem::size_of::<(f32, f32)>();
        let blocks = self.blocks.get().map_or(0, |(_, l)| {
            (l.fine.ranges.len() + l.coarse.ranges.len()) * range
        });
        let padded = self.padded.get().map_or(0, |p| p.2);
        blocks
            + padded
            + self
                .cells
                .iter()
                .map(|c| c.get().map_or(0, |c| c.2))
                .sum::<usize>()
    }

    /// Whether a grid of `dims` gets a padded copy (it must stay within a grid's limits).
    pub fn pads(dims: [usize; 3]) -> bool {
        dims.iter()
            .all(|&n| n + 2 * PAD <= crate::volume::MAX_AXIS_VOXELS)
    }

    /// The min/max blocks of `grid`: built now on first use (in the current rayon pool), kept
    /// after. An error if they were built for a grid of other dimensions or voxel type.
    pub fn blocks<T: Voxel>(&self, grid: &Grid<'_, T>) -> Result<&BlockLevels> {
        let shape = Shape {
            dims: grid.dims(),
            kind: T::KIND,
        };
        let (built, levels) = get_or_build(&self.blocks, || Ok((shape, BlockLevels::build(grid))))?;
        same_shape::<T>(*built, shape)?;
        Ok(levels)
    }
}

impl Prepared {
    /// The padded copy of `grid` ([`Padded`]), built on first use; `None` where the copy
    /// would exceed a grid's limits.
    ///
    /// # Errors
    /// As [`Self::blocks`], for a grid of other dims or voxel type than the first.
    pub fn padded<T: Voxel>(&self, grid: &Grid<'_, T>) -> Result<Option<Grid<'_, T>>> {
        let shape = Shape {
            dims: grid.dims(),
            kind: T::KIND,
        };
        if !Self::pads(grid.dims()) {
            return Ok(None);
        }
        let (built, data, _) = get_or_build(&self.padded, || {
            let copy = Padded::build(grid)?;
            let bytes = copy.len() * std::mem::size_of::<T>();
            Ok((shape, Box::new(copy) as Box<dyn Any + Send + Sync>, bytes))
        })?;
        same_shape::<T>(*built, shape)?;
        let data = data
            .downcast_ref::<Vec<T>>()
            .expect("a padded copy holds the voxel type of its shape");
        Ok(Grid::new(data, grid.dims().map(|n| n + 2 * PAD)).ok())
    }
}

impl Prepared {
    /// Per trilinear cell, the largest (`max`, for MIP) or smallest (MinIP) of its corners
    /// ([`CellBounds`]), built on first use and kept: rebuilding them would read every voxel
    /// on every MIP render. They cost one voxel's size per cell.
    ///
    /// # Errors
    /// As [`Self::blocks`], for a grid of other dims or voxel type than the first.
    pub fn cell_bounds<T: Voxel>(&self, grid: &Grid<'_, T>, max: bool) -> Result<&CellBounds<T>> {
        let shape = Shape {
            dims: grid.dims(),
            kind: T::KIND,
        };
        let (built, cells, _) = get_or_build(&self.cells[max as usize], || {
            let cells = CellBounds::build(grid, max)?;
            let bytes = cells.values.len() * std::mem::size_of::<T>();
            Ok((shape, Box::new(cells) as Box<dyn Any + Send + Sync>, bytes))
        })?;
        same_shape::<T>(*built, shape)?;
        Ok(cells
            .downcast_ref::<CellBounds<T>>()
            .expect("cell bounds hold the voxel type of their shape"))
    }
}

/// The value of `cell`, built by `build` first if the cell is empty. The build runs with no
/// lock held (see the module docs); `OnceLock::set` only moves the finished value in, so the
/// only wait left is for another thread's move.
fn get_or_build<V>(cell: &OnceLock<V>, build: impl FnOnce() -> Result<V>) -> Result<&V> {
    if let Some(v) = cell.get() {
        return Ok(v);
    }
    // Another render may have set it meanwhile; then ours is dropped.
    let _ = cell.set(build()?);
    Ok(cell.get().expect("a OnceLock holds a value once set"))
}

/// An error unless a structure built for `built` serves a grid of `shape`.
fn same_shape<T: Voxel>(built: Shape, shape: Shape) -> Result<()> {
    if built == shape {
        return Ok(());
    }
    Err(Error::Volume(format!(
        "the prepared structures were built for a {:?} {} grid, not this {:?} {} one \
         (make a new Prepared for each volume)",
        built.dims,
        kind_name(built.kind),
        shape.dims,
        T::NAME
    )))
}

fn kind_name(kind: VoxelKind) -> &'static str {
    match kind {
        VoxelKind::U8 => "uint8",
        VoxelKind::U16 => "uint16",
        VoxelKind::I16 => "int16",
        VoxelKind::F32 => "float32",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_bounds_are_built_once_per_kind_and_equal_a_fresh_build() {
        let data: Vec<u16> = (0..13 * 11 * 7).map(|i| (i * 7919 % 4001) as u16).collect();
        let grid = Grid::new(&data, [13, 11, 7]).unwrap();
        let p = Prepared::new();
        for max in [true, false] {
            let first = p.cell_bounds(&grid, max).unwrap() as *const CellBounds<u16>;
            let second = p.cell_bounds(&grid, max).unwrap();
            assert!(std::ptr::eq(first, second), "the second call rebuilt them");
            let fresh = CellBounds::build(&grid, max).unwrap();
            assert_eq!((second.dims, &second.values), (fresh.dims, &fresh.values));
        }
        let (hi, lo) = (
            p.cell_bounds(&grid, true).unwrap(),
            p.cell_bounds(&grid, false).unwrap(),
        );
        assert!(hi.values.iter().zip(&lo.values).all(|(h, l)| h >= l));
        assert!(hi.values != lo.values, "maxima and minima are kept apart");
        let other: Vec<u16> = vec![0; 5 * 5 * 5];
        let err = p
            .cell_bounds(&Grid::new(&other, [5, 5, 5]).unwrap(), true)
            .unwrap_err();
        assert!(err.to_string().contains("[13, 11, 7] uint16"), "{err}");
    }

    #[test]
    fn blocks_are_built_once_and_equal_a_fresh_build() {
        let data: Vec<u8> = (0..20 * 17 * 9).map(|i| (i * 37 % 251) as u8).collect();
        let grid = Grid::new(&data, [20, 17, 9]).unwrap();
        let p = Prepared::new();
        assert!(!p.is_built());
        let first = p.blocks(&grid).unwrap() as *const BlockLevels;
        let second = p.blocks(&grid).unwrap();
        assert!(
            std::ptr::eq(first, second),
            "the second call rebuilt the blocks"
        );
        let fresh = BlockLevels::build(&grid);
        assert_eq!(second.fine.ranges, fresh.fine.ranges);
        assert_eq!(second.coarse.ranges, fresh.coarse.ranges);
        assert_eq!(second.fine.blocks, fresh.fine.blocks);
    }

    #[test]
    fn the_padded_copy_repeats_the_nearest_voxel() {
        let d = [5usize, 4, 3];
        let data: Vec<u16> = (0..d[0] * d[1] * d[2])
            .map(|i| (i * 7919 % 1009) as u16)
            .collect();
        let grid = Grid::new(&data, d).unwrap();
        let p = Prepared::new();
        let padded = p.padded(&grid).unwrap().expect("small grids are padded");
        assert_eq!(padded.dims(), [5 + 2 * PAD, 4 + 2 * PAD, 3 + 2 * PAD]);
        let [px, py, pz] = padded.dims();
        for z in 0..pz {
            for y in 0..py {
                for x in 0..px {
                    // The voxel of the grid nearest to (x, y, z) - PAD, by clamping each axis.
                    let near = |i: usize, n: usize| {
                        (i as i64 - PAD as i64).clamp(0, n as i64 - 1) as usize
                    };
                    let want = data[(near(z, d[2]) * d[1] + near(y, d[1])) * d[0] + near(x, d[0])];
                    assert_eq!(padded.data()[(z * py + y) * px + x], want, "at {x} {y} {z}");
                }
            }
        }
        let again = p.padded(&grid).unwrap().unwrap();
        assert!(
            std::ptr::eq(again.data(), padded.data()),
            "the copy was built twice"
        );
        let other = vec![0u16; 6 * 4 * 3];
        let e = p
            .padded(&Grid::new(&other, [6, 4, 3]).unwrap())
            .unwrap_err();
        assert!(e.to_string().contains("[5, 4, 3] uint16"), "{e}");
    }

    #[test]
    fn another_grid_is_refused() {
        let a = vec![0u8; 8 * 8 * 8];
        let b = vec![0u8; 8 * 8 * 9];
        let c = vec![0u16; 8 * 8 * 8];
        let p = Prepared::new();
        p.blocks(&Grid::new(&a, [8, 8, 8]).unwrap()).unwrap();
        let e = p.blocks(&Grid::new(&b, [8, 8, 9]).unwrap()).unwrap_err();
        assert!(e.to_string().contains("[8, 8, 8] uint8"), "{e}");
        let e = p.blocks(&Grid::new(&c, [8, 8, 8]).unwrap()).unwrap_err();
        assert!(e.to_string().contains("uint16"), "{e}");
    }
}
