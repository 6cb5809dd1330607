//! Mesh statistics: area, enclosed volume, and the topology checks of a closed surface.

use std::collections::HashMap;

use glam::DVec3;

use crate::mesh::Mesh;

/// What [`Mesh::stats`] reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshStats {
    /// Vertex count.
    pub vertices: usize,
    /// Triangle count.
    pub triangles: usize,
    /// Sum of triangle areas, world units squared.
    pub area: f64,
    /// Signed enclosed volume by the divergence theorem (positive when the triangles face
    /// outward); meaningful for watertight meshes.
    pub volume: f64,
    /// Every edge belongs to exactly two triangles.
    pub watertight: bool,
    /// Every edge shared by two triangles is walked in opposite senses by them.
    pub consistently_oriented: bool,
    /// `V - E + F` (2 for a sphere, 0 for a torus).
    pub euler_characteristic: i64,
    /// Connected components (triangles joined through shared vertices).
    pub components: usize,
}

pub(crate) fn compute(mesh: &Mesh) -> MeshStats {
    let p = |i: u32| DVec3::from_array(mesh.vertices[i as usize]);
    let (mut area, mut volume) = (0.0, 0.0);
    let mut edges: HashMap<(u32, u32), (u32, u32)> = HashMap::new(); // undirected -> (a->b, b->a)
    for t in &mesh.triangles {
        let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
        area += 0.5 * (b - a).cross(c - a).length();
        volume += a.dot(b.cross(c)) / 6.0;
        for (u, v) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            let e = edges.entry((u.min(v), u.max(v))).or_insert((0, 0));
            if u < v {
                e.0 += 1;
            } else {
                e.1 += 1;
            }
        }
    }
    let watertight = edges.values().all(|&(f, b)| f + b == 2);
    let consistently_oriented = edges.values().all(|&(f, b)| f <= 1 && b <= 1);
    // Components by union-find over vertices.
    let mut parent: Vec<u32> = (0..mesh.vertices.len() as u32).collect();
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            parent[x as usize] = parent[parent[x as usize] as usize];
            x = parent[x as usize];
        }
        x
    }
    for t in &mesh.triangles {
        let r0 = find(&mut parent, t[0]);
        for &v in &t[1..] {
            let r = find(&mut parent, v);
            parent[r as usize] = r0;
        }
    }
    let mut roots: Vec<u32> = mesh
        .triangles
        .iter()
        .map(|t| find(&mut parent, t[0]))
        .collect();
    roots.sort_unstable();
    roots.dedup();
    let used = {
        let mut u = vec![false; mesh.vertices.len()];
        for t in &mesh.triangles {
            for &v in t {
                u[v as usize] = true;
            }
        }
        u.iter().filter(|&&x| x).count()
    };
    MeshStats {
        vertices: mesh.vertices.len(),
        triangles: mesh.triangles.len(),
        area,
        volume,
        watertight,
        consistently_oriented,
        euler_characteristic: used as i64 - edges.len() as i64 + mesh.triangles.len() as i64,
        components: roots.len(),
    }
}
