//! Scalar grids and their placement in world space.
//!
//! Index order is `(i, j, k) = (x, y, z)`, x fastest in memory: the C-order `[z, y, x]` arrays of
//! numpy, scikit-image and napari. Voxel values sit at voxel centres; voxel `(i, j, k)` has its
//! centre at `origin + direction * (spacing ⊙ (i, j, k))`. The volume's box reaches half a voxel
//! beyond the outer centres, `[-0.5, n - 0.5]` in index units on every axis; between the last
//! centre and the box edge a sample takes the value of the nearest centre (clamp to edge).

use glam::{DMat3, DVec3};

use crate::error::{Error, Result};
use crate::prepared::Prepared;

/// Largest number of voxels along one axis: index arithmetic stays exact in `f32` and `i32`.
pub const MAX_AXIS_VOXELS: usize = 1 << 20;

/// A voxel type the renderers read. Closed set: `u8`, `u16`, `i16`, `f32`.
pub trait Voxel: Copy + PartialOrd + Send + Sync + 'static {
    /// The numpy-style name of the type.
    const NAME: &'static str;
    /// Which of the supported types this is (the vector kernels read each type their way).
    const KIND: VoxelKind;
    /// A value above no level that [`Voxel::flag_above`] takes: the type's least, or NaN.
    const NEVER_ABOVE: Self;
    /// The value as `f32` (exact for every supported integer type).
    fn to_f32(self) -> f32;

    /// `volume` as the [`AnyVolume`] variant of this type.
    fn any(volume: Volume<'_, Self>) -> AnyVolume<'_>;

    /// Append to `out`, per value of `row`, 1 where `to_f32() > level` and 0 elsewhere (a NaN
    /// is not above).
    fn flag_above(row: &[Self], level: f32, out: &mut Vec<u8>) {
        out.extend(row.iter().map(|v| (v.to_f32() > level) as u8));
    }
}

/// The voxel types voxray renders.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VoxelKind {
    /// `u8`.
    U8,
    /// `u16`.
    U16,
    /// `i16`.
    I16,
    /// `f32`.
    F32,
}

macro_rules! impl_voxel {
    ($t:ty, $name:expr, $kind:ident) => {
        impl Voxel for $t {
            const NAME: &'static str = $name;
            const KIND: VoxelKind = VoxelKind::$kind;
            const NEVER_ABOVE: Self = <$t>::NAN;
            #[inline(always)]
            fn to_f32(self) -> f32 {
                self as f32
            }
            fn any(volume: Volume<'_, Self>) -> AnyVolume<'_> {
                AnyVolume::$kind(volume)
            }
        }
    };
    ($t:ty, $name:expr, $kind:ident, integer) => {
        impl Voxel for $t {
            const NAME: &'static str = $name;
            const KIND: VoxelKind = VoxelKind::$kind;
            const NEVER_ABOVE: Self = <$t>::MIN;
            #[inline(always)]
            fn to_f32(self) -> f32 {
                self as f32
            }
            fn any(volume: Volume<'_, Self>) -> AnyVolume<'_> {
                AnyVolume::$kind(volume)
            }

            /// In the integers: an integer is above `level` exactly when it is above
            /// `floor(level)`, and that compare vectorizes in the voxel type.
            fn flag_above(row: &[Self], level: f32, out: &mut Vec<u8>) {
                let t = level.floor();
                let n = out.len() + row.len();
                if level.is_nan() || t >= <$t>::MAX as f32 {
                    out.resize(n, 0);
                } else if t < <$t>::MIN as f32 {
                    out.resize(n, 1);
                } else {
                    let t = t as $t;
                    out.extend(row.iter().map(|&v| (v > t) as u8));
                }
            }
        }
    };
}
impl_voxel!(u8, "uint8", U8, integer);
impl_voxel!(u16, "uint16", U16, integer);
impl_voxel!(i16, "int16", I16, integer);
impl_voxel!(f32, "float32", F32);

/// A borrowed 3D grid of voxels, `data[(k * ny + j) * nx + i]`.
#[derive(Debug, Clone, Copy)]
pub struct Grid<'a, T> {
    data: &'a [T],
    dims: [usize; 3],
}

impl<'a, T: Voxel> Grid<'a, T> {
    /// Wrap `data` as a grid of `dims = [nx, ny, nz]` voxels.
    ///
    /// # Errors
    /// [`Error::Volume`] if a dimension is zero or too large, or `data` has the wrong length.
    pub fn new(data: &'a [T], dims: [usize; 3]) -> Result<Self> {
        for (axis, &n) in ["x", "y", "z"].iter().zip(dims.iter()) {
            if n == 0 {
                return Err(Error::Volume(format!("dimension along {axis} is zero")));
            }
            if n > MAX_AXIS_VOXELS {
                return Err(Error::Volume(format!(
                    "dimension along {axis} is {n}, above the limit of {MAX_AXIS_VOXELS}"
                )));
            }
        }
        let count = dims[0]
            .checked_mul(dims[1])
            .and_then(|v| v.checked_mul(dims[2]))
            .ok_or_else(|| Error::Volume("voxel count overflows".into()))?;
        if count != data.len() {
            return Err(Error::Volume(format!(
                "{} values given for a {}x{}x{} grid ({count} voxels)",
                data.len(),
                dims[0],
                dims[1],
                dims[2]
            )));
        }
        Ok(Grid { data, dims })
    }

    /// `[nx, ny, nz]`.
    #[inline]
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// The voxels, x fastest.
    #[inline]
    pub fn data(&self) -> &'a [T] {
        self.data
    }

    /// The voxel at `(i, j, k)`; panics when out of range (use in tests and setup only).
    #[inline]
    pub fn get(&self, i: usize, j: usize, k: usize) -> T {
        self.data[(k * self.dims[1] + j) * self.dims[0] + i]
    }

    /// Smallest and largest value (`f32`); NaNs are ignored.
    pub fn value_range(&self) -> (f32, f32) {
        let mut lo = f32::INFINITY;
        let mut hi = f32::NEG_INFINITY;
        for v in self.data {
            let v = v.to_f32();
            lo = lo.min(v);
            hi = hi.max(v);
        }
        (lo, hi)
    }
}

/// The smallest and largest spacing a geometry may have, in its own unit.
pub const MIN_SPACING: f64 = 1e-6;
/// See [`MIN_SPACING`].
pub const MAX_SPACING: f64 = 1e6;
/// Largest origin coordinate.
pub const MAX_COORDINATE: f64 = 1e12;

/// Where a grid sits in world space: spacing, origin and direction, all in `(x, y, z)` order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Distance between voxel centres along i, j, k, in world units.
    pub spacing: [f64; 3],
    /// World position of the centre of voxel `(0, 0, 0)`.
    pub origin: [f64; 3],
    /// Columns are the world directions of the i, j and k axes (unit length after validation).
    pub direction: [[f64; 3]; 3],
}

impl Default for Geometry {
    fn default() -> Self {
        Geometry {
            spacing: [1.0; 3],
            origin: [0.0; 3],
            direction: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        }
    }
}

impl Geometry {
    /// Validated geometry. `direction[c]` is column `c`: the world direction of index axis `c`.
    ///
    /// # Errors
    /// [`Error::Volume`] for spacing that is not finite and positive, a non-finite origin, or a
    /// direction matrix that is singular or not finite.
    pub fn new(spacing: [f64; 3], origin: [f64; 3], direction: [[f64; 3]; 3]) -> Result<Self> {
        for (axis, s) in ["x", "y", "z"].iter().zip(spacing) {
            if !(s.is_finite() && s > 0.0) {
                return Err(Error::Volume(format!(
                    "spacing along {axis} must be finite and positive, got {s:.6e}"
                )));
            }
            // Far outside any unit's sane range, positions and steps lose their precision
            // (a ray of 1e-120 spacing never advances).
            if !(MIN_SPACING..=MAX_SPACING).contains(&s) {
                return Err(Error::Volume(format!(
                    "spacing along {axis} of {s:.3e} is outside {MIN_SPACING:e} to {MAX_SPACING:e}"
                )));
            }
        }
        if origin
            .iter()
            .any(|v| !v.is_finite() || v.abs() > MAX_COORDINATE)
        {
            return Err(Error::Volume(format!(
                "origin must be finite and within {MAX_COORDINATE:e}, got {:?}",
                origin.map(|v| format!("{v:.6e}"))
            )));
        }
        if direction.iter().flatten().any(|v| !v.is_finite()) {
            return Err(Error::Volume("direction matrix must be finite".into()));
        }
        let mut cols = direction.map(DVec3::from_array);
        for (c, col) in cols.iter_mut().enumerate() {
            let len = col.length();
            if len < 1e-12 {
                return Err(Error::Volume(format!(
                    "direction matrix is singular (column {c} is zero)"
                )));
            }
            *col /= len;
        }
        let det = DMat3::from_cols(cols[0], cols[1], cols[2]).determinant();
        if det.abs() < 1e-6 {
            return Err(Error::Volume(format!(
                "direction matrix is singular (determinant {det:.3e})"
            )));
        }
        Ok(Geometry {
            spacing,
            origin,
            direction: cols.map(|c| c.to_array()),
        })
    }

    /// The matrix that takes central differences in index space (value per voxel along i, j,
    /// k) to a world gradient (value per world unit along x, y, z): the inverse transpose of
    /// [`Self::index_to_world_linear`], which is `direction * diag(1 / spacing)` when the
    /// direction is orthonormal.
    pub fn gradient_to_world(&self) -> DMat3 {
        let d = DMat3::from_cols_array_2d(&self.direction);
        let inv_s = DMat3::from_diagonal(DVec3::from_array(self.spacing).recip());
        let dtd = d.transpose() * d;
        let orthonormal = (dtd - DMat3::IDENTITY)
            .to_cols_array()
            .iter()
            .all(|v| v.abs() < 1e-5);
        if orthonormal {
            // D^-T = D (to the precision of the direction cosines files store): the
            // product, as always.
            d * inv_s
        } else {
            // A sheared grid (a tilted CT gantry): a gradient's index-space differences turn
            // into world units by the inverse transpose of index -> world.
            self.index_to_world_linear().inverse().transpose()
        }
    }

    /// The linear part of index -> world: `direction * diag(spacing)`.
    pub fn index_to_world_linear(&self) -> DMat3 {
        let d = self.direction.map(DVec3::from_array);
        DMat3::from_cols(
            d[0] * self.spacing[0],
            d[1] * self.spacing[1],
            d[2] * self.spacing[2],
        )
    }

    /// World position of the continuous index `ijk`.
    pub fn index_to_world(&self, ijk: DVec3) -> DVec3 {
        DVec3::from_array(self.origin) + self.index_to_world_linear() * ijk
    }

    /// Continuous index of world position `p`.
    pub fn world_to_index(&self, p: DVec3) -> DVec3 {
        self.index_to_world_linear().inverse() * (p - DVec3::from_array(self.origin))
    }

    /// The eight world-space corners of the box `[-0.5, n - 0.5]^3` of a grid of `dims`.
    pub fn box_corners(&self, dims: [usize; 3]) -> [DVec3; 8] {
        let hi = DVec3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64) - 0.5;
        let mut out = [DVec3::ZERO; 8];
        for (c, corner) in out.iter_mut().enumerate() {
            let pick = |bit: usize, h: f64| if c & bit != 0 { h } else { -0.5 };
            *corner = self.index_to_world(DVec3::new(pick(1, hi.x), pick(2, hi.y), pick(4, hi.z)));
        }
        out
    }

    /// World-space centre of the box of a grid of `dims`.
    pub fn box_center(&self, dims: [usize; 3]) -> DVec3 {
        let c = DVec3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64) * 0.5 - 0.5;
        self.index_to_world(c)
    }

    /// The smallest of the three spacings.
    pub fn min_spacing(&self) -> f64 {
        self.spacing.iter().copied().fold(f64::INFINITY, f64::min)
    }
}

/// A grid placed in world space.
#[derive(Debug, Clone, Copy)]
pub struct Volume<'a, T> {
    /// The voxels.
    pub grid: Grid<'a, T>,
    /// Their placement.
    pub geometry: Geometry,
    /// Structures kept across renders of these voxels (none: each render builds its own).
    pub prepared: Option<&'a Prepared>,
}

impl<'a, T: Voxel> Volume<'a, T> {
    /// A volume of `grid` placed by `geometry`.
    pub fn new(grid: Grid<'a, T>, geometry: Geometry) -> Self {
        Volume {
            grid,
            geometry,
            prepared: None,
        }
    }

    /// This volume, its renders keeping what they build from the voxels in `prepared` (see
    /// [`Prepared`]: it must not outlive a change to the voxels).
    pub fn with_prepared(self, prepared: &'a Prepared) -> Self {
        Volume {
            prepared: Some(prepared),
            ..self
        }
    }
}

/// A volume of any supported voxel type, dispatched without virtual calls.
#[derive(Debug, Clone, Copy)]
pub enum AnyVolume<'a> {
    /// 8-bit unsigned.
    U8(Volume<'a, u8>),
    /// 16-bit unsigned.
    U16(Volume<'a, u16>),
    /// 16-bit signed (CT Hounsfield units).
    I16(Volume<'a, i16>),
    /// 32-bit float.
    F32(Volume<'a, f32>),
}

impl<'a, T: Voxel> From<Volume<'a, T>> for AnyVolume<'a> {
    fn from(volume: Volume<'a, T>) -> Self {
        T::any(volume)
    }
}

/// Run `$body` with `$v` bound to the typed volume inside an [`AnyVolume`].
#[macro_export]
macro_rules! with_volume {
    ($any:expr, $v:ident => $body:expr) => {
        match $any {
            $crate::volume::AnyVolume::U8($v) => $body,
            $crate::volume::AnyVolume::U16($v) => $body,
            $crate::volume::AnyVolume::I16($v) => $body,
            $crate::volume::AnyVolume::F32($v) => $body,
        }
    };
}

impl AnyVolume<'_> {
    /// The structures its renders keep, if any ([`Volume::with_prepared`]).
    pub fn prepared(&self) -> Option<&Prepared> {
        with_volume!(self, v => v.prepared)
    }

    /// `[nx, ny, nz]`.
    pub fn dims(&self) -> [usize; 3] {
        with_volume!(self, v => v.grid.dims())
    }
    /// The volume's geometry.
    pub fn geometry(&self) -> &Geometry {
        with_volume!(self, v => &v.geometry)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The integer compare equals the definition, `to_f32() > level`, at and around every
    /// kind of level: integers, fractions, the ends of each range, beyond them, NaN.
    #[test]
    fn flags_above_follow_the_float_compare() {
        fn check<T: Voxel>(values: &[T]) {
            let levels = [
                -40000.5,
                -32768.0,
                -32767.5,
                -1.0,
                -0.5,
                0.0,
                0.25,
                1.0,
                99.5,
                100.0,
                254.5,
                255.0,
                255.5,
                32767.0,
                65534.5,
                65535.0,
                70000.0,
                f32::NAN,
                f32::INFINITY,
                f32::NEG_INFINITY,
            ];
            for level in levels {
                let mut got = Vec::new();
                T::flag_above(values, level, &mut got);
                let want: Vec<u8> = values.iter().map(|v| (v.to_f32() > level) as u8).collect();
                assert_eq!(got, want, "{} at {level}", T::NAME);
            }
        }
        check(&(0..=255u8).collect::<Vec<_>>());
        check(&[0u16, 1, 99, 100, 101, 255, 256, 32767, 65534, 65535]);
        check(&[-32768i16, -32767, -2, -1, 0, 1, 99, 100, 101, 32766, 32767]);
        check(&[f32::NAN, -1.0, 0.0, 0.25, 100.0, 1e9]);
    }

    #[test]
    fn grid_rejects_bad_shapes() {
        let data = [0u8; 8];
        assert!(Grid::new(&data, [2, 2, 2]).is_ok());
        let e = Grid::new(&data, [0, 2, 2]).unwrap_err().to_string();
        assert!(e.contains("along x is zero"), "{e}");
        assert!(Grid::new(&data, [2, 2, 3]).is_err());
    }

    #[test]
    fn geometry_rejects_bad_values() {
        let id = Geometry::default().direction;
        let e = Geometry::new([1.0, 0.0, 1.0], [0.0; 3], id)
            .unwrap_err()
            .to_string();
        assert!(e.contains("spacing along y"), "{e}");
        assert!(Geometry::new([1.0, f64::NAN, 1.0], [0.0; 3], id).is_err());
        let singular = [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        let e = Geometry::new([1.0; 3], [0.0; 3], singular)
            .unwrap_err()
            .to_string();
        assert!(e.contains("singular"), "{e}");
    }

    #[test]
    fn index_world_round_trip_with_oblique_direction() {
        let (c, s) = (0.6f64, 0.8f64);
        let dir = [[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]];
        let g = Geometry::new([0.5, 0.7, 3.0], [10.0, -4.0, 2.0], dir).unwrap();
        let ijk = DVec3::new(3.0, 5.5, -0.5);
        let w = g.index_to_world(ijk);
        // Column i scaled by its spacing, by hand.
        let by_hand = DVec3::new(10.0, -4.0, 2.0)
            + DVec3::new(c, s, 0.0) * 0.5 * 3.0
            + DVec3::new(-s, c, 0.0) * 0.7 * 5.5
            + DVec3::new(0.0, 0.0, 1.0) * 3.0 * -0.5;
        assert!((w - by_hand).length() < 1e-12);
        assert!((g.world_to_index(w) - ijk).length() < 1e-12);
    }
}
