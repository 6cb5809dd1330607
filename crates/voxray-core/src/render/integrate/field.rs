//! Reading the field and its gradient for the colour modes (DVR and iso).

use glam::{Mat3, Vec3};

use crate::sampling::{Interpolation, Sampler};
use crate::volume::{Geometry, Voxel};

/// Per render: reading the field and its gradient.
pub(crate) struct Field<'s, 'a, T> {
    pub sampler: &'s Sampler<'a, T>,
    pub interpolation: Interpolation,
    /// Index-space differences to a world gradient.
    pub to_world: Mat3,
}

impl<'s, 'a, T: Voxel> Field<'s, 'a, T> {
    /// The field `sampler` reads, placed by `geometry`.
    pub(crate) fn new(
        sampler: &'s Sampler<'a, T>,
        interpolation: Interpolation,
        geometry: &Geometry,
    ) -> Self {
        Field {
            sampler,
            interpolation,
            to_world: geometry.gradient_to_world().as_mat3(),
        }
    }

    #[inline]
    pub(crate) fn value(&self, p: [f32; 3]) -> f32 {
        self.sampler.sample(p, self.interpolation)
    }

    /// The world gradient at index position `p` (central differences of the trilinear field).
    #[inline]
    pub(crate) fn gradient(&self, p: [f32; 3]) -> Vec3 {
        self.to_world * Vec3::from_array(self.sampler.central_difference(p))
    }
}

/// The shading normal from a gradient: toward lower values, unit length (zero if flat).
#[inline]
pub(crate) fn normal(g: Vec3) -> Vec3 {
    (-g).normalize_or_zero()
}
