//! Triangle meshes: extraction by marching cubes ([`marching_cubes`]) and their statistics.

mod cell_cases;
mod cell_surface;
mod edge_ids;
#[cfg(target_arch = "x86_64")]
mod edge_list;
#[cfg(target_arch = "x86_64")]
mod edge_vertices;
pub mod marching_cubes;
pub mod raster;
mod row_mask;
mod stats;

pub use marching_cubes::{isosurface, isosurface_brick, isosurface_slab_times, IsoSettings};
pub use raster::{render_mesh, MeshImage, Shading};
pub use stats::MeshStats;

/// Whether the AVX-512 kernels of marching cubes run here ([`cell_cases`], [`edge_ids`]): the
/// CPU has AVX2, AVX-512 (F, BW, DQ, VBMI, VBMI2, VPOPCNTDQ) and GFNI, and `VOXRAY_SIMD` is not
/// `0` (checked once per process).
fn avx512() -> bool {
    use std::sync::atomic::{AtomicU8, Ordering};
    static STATE: AtomicU8 = AtomicU8::new(0);
    match STATE.load(Ordering::Relaxed) {
        1 => false,
        2 => true,
        _ => {
            let yes = crate::sampling::avx2::available() && avx512_detected();
            STATE.store(if yes { 2 } else { 1 }, Ordering::Relaxed);
            yes
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn avx512_detected() -> bool {
    is_x86_feature_detected!("avx512f")
        && is_x86_feature_detected!("avx512bw")
        && is_x86_feature_detected!("avx512dq")
        && is_x86_feature_detected!("avx512vbmi")
        && is_x86_feature_detected!("avx512vbmi2")
        && is_x86_feature_detected!("avx512vpopcntdq")
        && is_x86_feature_detected!("gfni")
}

#[cfg(not(target_arch = "x86_64"))]
fn avx512_detected() -> bool {
    false
}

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
