//! Coincident vertices of a marching-cubes mesh made one, and the zero-area triangles that
//! leaves dropped.
//!
//! Where the field equals the level at a voxel, the vertices of every crossed edge through
//! that voxel lie on it: several vertices at one point, and triangles between them with no
//! area. Distinct grid edges share nothing but their ends, so two vertices can coincide only
//! at a voxel centre: only the vertices there (a whole index on every axis) are compared, by
//! their exact positions. Each vertex's representative is the first vertex at its position;
//! the kept vertices keep their order, so the result does not depend on the thread count.

use rayon::prelude::*;

use crate::mesh::Mesh;
use crate::volume::Geometry;

/// How far from a whole index (in voxels) a vertex may lie and still be taken as on a voxel
/// centre: far above the rounding of the world placement, far below any edge fraction that
/// marching cubes leaves off a centre (those are compared exactly afterwards anyway).
const ON_CENTRE: f64 = 1e-6;

/// `mesh` (made by marching cubes on a grid placed by `geometry`) with its coincident vertices
/// made one and the triangles that then repeat a vertex dropped (see the module docs).
pub fn merge_at_voxels(mut mesh: Mesh, geometry: &Geometry) -> Mesh {
    let from_world = geometry.index_to_world_linear().inverse();
    let origin = glam::DVec3::from_array(geometry.origin);
    // +0.0 makes -0.0 and 0.0 one key; each candidate carries its key, so the sort reads no
    // vertices.
    let key = |v: &[f64; 3]| v.map(|c| (c + 0.0).to_bits());
    let mut candidates: Vec<([u64; 3], u32)> = mesh
        .vertices
        .par_iter()
        .enumerate()
        .filter_map(|(i, v)| {
            let ijk = from_world * (glam::DVec3::from_array(*v) - origin);
            let whole = ijk.to_array().iter().all(|&c| {
                // Whole indices are small: the cast is exact for them (and `round` is a
                // library call on baseline x86_64).
                let f = (c - (c as i64) as f64).abs();
                f < ON_CENTRE || 1.0 - f < ON_CENTRE
            });
            whole.then(|| (key(v), i as u32))
        })
        .collect();
    if candidates.len() < 2 {
        return mesh;
    }
    // Keys with the index after them are distinct, so the order is fixed, and a group's first
    // is the first vertex at its position.
    candidates.par_sort_unstable();
    let n = mesh.vertices.len();
    // Each vertex's representative (the first at its position); none merged: done.
    let mut remap: Vec<u32> = (0..n as u32).collect();
    let mut merged_any = false;
    for pair in candidates.windows(2) {
        if pair[0].0 == pair[1].0 {
            remap[pair[1].1 as usize] = remap[pair[0].1 as usize];
            merged_any = true;
        }
    }
    if !merged_any {
        return mesh;
    }
    // The new index of each vertex, in one pass (a representative comes before the vertices
    // it stands for), the kept vertices moved down in place.
    let mut kept = 0usize;
    for i in 0..n {
        let r = remap[i] as usize;
        if r == i {
            remap[i] = kept as u32;
            mesh.vertices[kept] = mesh.vertices[i];
            mesh.normals[kept] = mesh.normals[i];
            kept += 1;
        } else {
            remap[i] = remap[r];
        }
    }
    mesh.vertices.truncate(kept);
    mesh.normals.truncate(kept);
    mesh.triangles
        .par_iter_mut()
        .for_each(|t| *t = t.map(|v| remap[v as usize]));
    mesh.triangles
        .retain(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2]);
    mesh
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vertices_on_one_voxel_centre_become_one_and_flat_triangles_go() {
        let g = Geometry::new(
            [2.0, 1.0, 1.0],
            [1.0, 0.0, 0.0],
            Geometry::default().direction,
        )
        .unwrap();
        // Vertex 1 and 3 both sit on voxel (1, 0, 0) at world (3, 0, 0), -0.0 in one of them;
        // vertex 4 lies half a voxel off any centre and stays even where it repeats vertex 2.
        let mesh = Mesh {
            vertices: vec![
                [1.0, 0.0, 0.0],
                [3.0, 0.0, 0.0],
                [1.0, 0.5, 0.0],
                [3.0, -0.0, 0.0],
                [1.0, 0.5, 0.0],
            ],
            normals: vec![[0.0, 0.0, 1.0]; 5],
            triangles: vec![[0, 1, 2], [1, 3, 2], [0, 3, 4]],
        };
        let m = merge_at_voxels(mesh, &g);
        assert_eq!(m.vertices.len(), 4);
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 1, 3]]);
        assert_eq!(m.vertices[3], [1.0, 0.5, 0.0]);
    }
}
