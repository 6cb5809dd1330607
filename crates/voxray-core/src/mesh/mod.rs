//! Triangle meshes: extraction by marching cubes ([`marching_cubes`]), coincident vertices
//! made one ([`merge`]), and their statistics.

mod cell_cases;
mod cell_surface;
mod edge_ids;
#[cfg(all(target_arch = "x86_64", feature = "simd"))]
mod edge_list;
#[cfg(all(target_arch = "x86_64", feature = "simd"))]
mod edge_vertices;
pub mod marching_cubes;
pub mod merge;
pub mod raster;
mod row_mask;
mod stats;

pub use marching_cubes::{
    isosurface, isosurface_brick, isosurface_slab_times, IsoSettings, DEFAULT_MAX_TRIANGLES,
};
pub use merge::merge_at_voxels;
pub use raster::{render_mesh, MeshImage, Shading};
pub use stats::MeshStats;

/// Where the level crosses an edge whose one end is missing (NaN, which counts as below the
/// level): half way, where the nearest voxel changes from the valid end to the missing one,
/// with the normal along the edge towards the missing end. A fraction from the values would
/// be NaN, and the surface would have holes (or points nowhere) around every missing voxel.
pub(crate) const NAN_END: f32 = 0.5;

/// An indexed triangle mesh in world coordinates.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Mesh {
    /// Vertex positions, world `(x, y, z)`.
    pub vertices: Vec<[f64; 3]>,
    /// Unit vertex normals from the field's gradient, pointing toward lower values.
    pub normals: Vec<[f32; 3]>,
    /// Triangles as vertex indices, counterclockwise seen from the side the normals face.
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    /// Area, enclosed volume, topology; see [`MeshStats`].
    pub fn stats(&self) -> MeshStats {
        stats::compute(self)
    }
}
