//! Bricks of a larger volume and the partial images they render to.
//!
//! A brick owns the voxels `[lo, hi)` of the global grid, i.e. the index-space box
//! `[lo - 0.5, hi - 0.5)` (closed at the global box's far faces), and carries its voxels plus a
//! ghost layer so that interpolation near its faces reads the same values the whole volume
//! would. A sample belongs to the brick whose box holds it, so bricks never take a sample twice.
//! Partial images combine by sum (X-ray, average), max (MIP) or min (MinIP), all commutative
//! and associative.

use crate::camera::ResolvedCamera;
use crate::error::{Error, Result};
use crate::render::{Image, Mode};
use crate::volume::{Geometry, Grid, Voxel};

/// The whole volume a brick belongs to: its grid size and placement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalGrid {
    /// `[nx, ny, nz]` of the whole volume.
    pub dims: [usize; 3],
    /// Placement of the whole volume.
    pub geometry: Geometry,
}

/// A piece of the global grid.
#[derive(Debug, Clone, Copy)]
pub struct Brick<'a, T> {
    /// The brick's voxels including its ghost layer.
    pub grid: Grid<'a, T>,
    /// Global index of `grid`'s voxel `(0, 0, 0)`.
    pub offset: [usize; 3],
    /// First owned voxel, global index.
    pub lo: [usize; 3],
    /// One past the last owned voxel, global index.
    pub hi: [usize; 3],
}

impl<'a, T: Voxel> Brick<'a, T> {
    /// The whole volume as one brick.
    pub fn whole(grid: Grid<'a, T>) -> Self {
        Brick {
            grid,
            offset: [0; 3],
            lo: [0; 3],
            hi: grid.dims(),
        }
    }

    /// The brick must sit inside the global grid and carry one ghost voxel wherever its owned
    /// region does not reach the global edge.
    pub fn validate(&self, global: &GlobalGrid) -> Result<()> {
        self.validate_ghost(global, 1)
    }

    /// As [`Self::validate`], with `ghost` voxels.
    pub fn validate_ghost(&self, global: &GlobalGrid, ghost: usize) -> Result<()> {
        let d = self.grid.dims();
        for a in 0..3 {
            let end = self.offset[a] + d[a];
            let ok = self.lo[a] < self.hi[a]
                && self.hi[a] <= global.dims[a]
                && end <= global.dims[a]
                && self.offset[a] <= self.lo[a].saturating_sub(ghost)
                && end >= (self.hi[a] + ghost).min(global.dims[a]);
            if !ok {
                return Err(Error::Volume(format!(
                    "brick axis {a}: owned [{}, {}) with data [{}, {end}) in a grid of {} \
                     needs {ghost} ghost voxel(s) inside the grid",
                    self.lo[a], self.hi[a], self.offset[a], global.dims[a]
                )));
            }
        }
        Ok(())
    }
}

/// The order in which the bricks owning `[lo, hi)` voxel ranges lie along the rays of
/// `camera`, front first, for compositing colour partial images.
///
/// Every ray moves monotonically along each index axis, so a brick further along a ray is
/// never nearer on any axis: the sum over axes of a brick's rank along the ray direction (its
/// face toward the camera for parallel rays, its distance from the eye's slab for rays from an
/// eye) orders any two bricks one ray meets. Bricks that tie never share a ray.
pub fn front_to_back(
    bricks: &[([usize; 3], [usize; 3])],
    global: &GlobalGrid,
    camera: &ResolvedCamera,
) -> Vec<usize> {
    let g = &global.geometry;
    let to_index = g.index_to_world_linear().inverse();
    let origin = glam::DVec3::from_array(g.origin);
    let key = |&(lo, hi): &([usize; 3], [usize; 3])| -> f64 {
        let (lo, hi) = (lo.map(|v| v as f64 - 0.5), hi.map(|v| v as f64 - 0.5));
        if camera.perspective {
            let e = to_index * (camera.eye - origin);
            (0..3)
                .map(|a| (lo[a] - e[a]).max(e[a] - hi[a]).max(0.0))
                .sum()
        } else {
            let d = to_index * camera.forward;
            (0..3)
                .map(|a| {
                    if d[a] > 0.0 {
                        lo[a]
                    } else if d[a] < 0.0 {
                        -hi[a]
                    } else {
                        0.0
                    }
                })
                .sum()
        }
    };
    let keys: Vec<f64> = bricks.iter().map(key).collect();
    let mut order: Vec<usize> = (0..bricks.len()).collect();
    order.sort_by(|&a, &b| keys[a].total_cmp(&keys[b]).then(a.cmp(&b)));
    order
}

/// A brick's contribution to an image, before the final mapping.
#[derive(Debug, Clone, PartialEq)]
pub struct Partial {
    /// The mode that made it.
    pub mode: Mode,
    /// The camera, resolved for the global volume.
    pub camera: ResolvedCamera,
    /// Sample distance.
    pub step: f64,
    /// Per pixel: the sum of `f * weight` (X-ray, average), or the extreme (MIP, MinIP).
    pub value: Vec<f64>,
    /// Per pixel: the ray parameter of the extreme value (NaN when none), if asked for.
    pub depth: Option<Vec<f32>>,
    /// Per pixel: the length of the ray's chord through the global box (0 when it misses).
    pub chord: Vec<f32>,
}

impl Partial {
    /// The identity of the mode's reduction.
    pub(crate) fn empty_value(mode: Mode) -> f64 {
        match mode {
            Mode::Xray | Mode::Average => 0.0,
            Mode::Mip => f64::NEG_INFINITY,
            Mode::Minip => f64::INFINITY,
        }
    }

    /// Fold `other` (another brick of the same render) into `self`.
    pub fn combine(&mut self, other: &Partial) -> Result<()> {
        if self.mode != other.mode || self.value.len() != other.value.len() {
            return Err(Error::Parameter {
                name: "partial",
                message: "partial images of different renders cannot be combined".into(),
            });
        }
        for p in 0..self.value.len() {
            let (a, b) = (self.value[p], other.value[p]);
            // Ties go to the nearer sample: the first one along the ray, as in one brick.
            let db = other.depth.as_ref().map_or(f32::NAN, |d| d[p]);
            let nearer = |da: f32| db.is_finite() && (!da.is_finite() || db < da);
            let take_other = match self.mode {
                Mode::Xray | Mode::Average => {
                    self.value[p] = a + b;
                    false
                }
                Mode::Mip => b > a || (b == a && self.depth.as_ref().is_some_and(|d| nearer(d[p]))),
                Mode::Minip => {
                    b < a || (b == a && self.depth.as_ref().is_some_and(|d| nearer(d[p])))
                }
            };
            if take_other {
                self.value[p] = b;
                if let Some(d) = self.depth.as_mut() {
                    d[p] = db;
                }
            }
        }
        Ok(())
    }

    /// The final image: averages divided by chord length, misses set to `background`.
    pub fn finish(self, background: f32) -> Image {
        let hit: Vec<bool> = self.chord.iter().map(|&c| c > 0.0).collect();
        let values = self
            .value
            .iter()
            .zip(&self.chord)
            .map(|(&v, &c)| {
                if c <= 0.0 || !v.is_finite() {
                    background
                } else if self.mode == Mode::Average {
                    (v / c as f64) as f32
                } else {
                    v as f32
                }
            })
            .collect();
        Image {
            width: self.camera.width,
            height: self.camera.height,
            values,
            depth: self.depth,
            hit,
            camera: self.camera,
            step: self.step,
        }
    }
}
