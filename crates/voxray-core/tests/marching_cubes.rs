//! Marching cubes against analytic surfaces and the topology a closed surface must have.

use glam::DVec3;
use voxray_core::{isosurface, Exec, Geometry, Grid, IsoSettings, Mesh};

fn field(d: [usize; 3], spacing: [f64; 3], f: impl Fn(DVec3) -> f32) -> Vec<f32> {
    let mut out = Vec::with_capacity(d[0] * d[1] * d[2]);
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                out.push(f(DVec3::new(
                    i as f64 * spacing[0],
                    j as f64 * spacing[1],
                    k as f64 * spacing[2],
                )));
            }
        }
    }
    out
}

fn mesh_of(
    data: &[f32],
    d: [usize; 3],
    spacing: [f64; 3],
    level: f32,
    threads: Option<usize>,
) -> Mesh {
    let g = Geometry::new(spacing, [0.0; 3], Geometry::default().direction).unwrap();
    isosurface(
        &Grid::new(data, d).unwrap(),
        &g,
        &IsoSettings {
            level,
            exec: Exec {
                threads,
                ..Default::default()
            },
            ..Default::default()
        },
    )
    .unwrap()
}

fn outward_fraction(m: &Mesh, centre: DVec3) -> f64 {
    let mut good = 0;
    for t in &m.triangles {
        let [a, b, c] = t.map(|v| DVec3::from_array(m.vertices[v as usize]));
        let n = (b - a).cross(c - a);
        if n.dot((a + b + c) / 3.0 - centre) > 0.0 {
            good += 1;
        }
    }
    good as f64 / m.triangles.len() as f64
}

#[test]
fn sphere_area_volume_and_topology() {
    let r = 20.0;
    let c = DVec3::splat(24.3);
    let d = [50usize; 3];
    let data = field(d, [1.0; 3], |p| (r - (p - c).length()) as f32);
    let m = mesh_of(&data, d, [1.0; 3], 0.0, None);
    let s = m.stats();
    let area = 4.0 * std::f64::consts::PI * r * r;
    let vol = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    assert!(
        (s.area / area - 1.0).abs() < 0.01,
        "area {} vs {area}",
        s.area
    );
    assert!(
        (s.volume / vol - 1.0).abs() < 0.01,
        "volume {} vs {vol}",
        s.volume
    );
    assert!(s.watertight && s.consistently_oriented, "{s:?}");
    assert_eq!((s.euler_characteristic, s.components), (2, 1), "{s:?}");
    assert_eq!(outward_fraction(&m, c), 1.0);
    // Vertex normals point outward too (toward lower values), and lie on the sphere.
    for (v, n) in m.vertices.iter().zip(&m.normals) {
        let radial = (DVec3::from_array(*v) - c).normalize();
        assert!(radial.dot(n.map(|x| x as f64).into()) > 0.99);
        assert!(((DVec3::from_array(*v) - c).length() - r).abs() < 0.05);
    }
}

#[test]
fn torus_has_euler_characteristic_zero() {
    let (big, small) = (14.0, 5.0);
    let c = DVec3::new(20.5, 20.5, 12.2);
    let d = [42usize, 42, 25];
    let data = field(d, [1.0; 3], |p| {
        let q = p - c;
        let ring = ((q.x * q.x + q.y * q.y).sqrt() - big).hypot(q.z);
        (small - ring) as f32
    });
    let s = mesh_of(&data, d, [1.0; 3], 0.0, Some(2)).stats();
    assert!(s.watertight && s.consistently_oriented, "{s:?}");
    assert_eq!((s.euler_characteristic, s.components), (0, 1), "{s:?}");
    let area = 4.0 * std::f64::consts::PI.powi(2) * big * small;
    assert!(
        (s.area / area - 1.0).abs() < 0.01,
        "area {} vs {area}",
        s.area
    );
}

#[test]
fn anisotropic_spacing_makes_the_right_ellipsoid() {
    // A sphere of radius 18 in world units sampled with slices 3 apart.
    let r = 18.0;
    let c = DVec3::new(21.0, 21.0, 21.0);
    let d = [44usize, 44, 15];
    let sp = [1.0, 1.0, 3.0];
    let data = field(d, sp, |p| (r - (p - c).length()) as f32);
    let s = mesh_of(&data, d, sp, 0.0, None).stats();
    let vol = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    assert!(
        (s.volume / vol - 1.0).abs() < 0.01,
        "volume {} vs {vol}",
        s.volume
    );
    assert!(s.watertight && s.euler_characteristic == 2);
}

#[test]
fn random_fields_give_closed_oriented_manifolds() {
    // Noise is full of ambiguous faces; a border below the level closes every surface.
    let d = [23usize, 19, 21];
    let mut state = 0x1234_5678_9abc_def0u64;
    let mut data = Vec::new();
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let border =
                    i == 0 || j == 0 || k == 0 || i == d[0] - 1 || j == d[1] - 1 || k == d[2] - 1;
                data.push(if border {
                    -1.0
                } else {
                    (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5
                });
            }
        }
    }
    for level in [-0.2f32, 0.0, 0.31] {
        let s = mesh_of(&data, d, [1.0; 3], level, None).stats();
        assert!(s.triangles > 1000);
        assert!(s.watertight, "level {level}: {s:?}");
        assert!(s.consistently_oriented, "level {level}: {s:?}");
        assert!(s.volume > 0.0, "level {level}: triangles must face outward");
    }
}

#[test]
fn mesh_is_the_same_for_any_thread_count() {
    let d = [37usize, 33, 41];
    let data = field(d, [1.0; 3], |p| {
        ((p.x * 0.3).sin() + (p.y * 0.2).cos() * (p.z * 0.25).sin()) as f32
    });
    let one = mesh_of(&data, d, [1.0; 3], 0.1, Some(1));
    for t in [2, 4] {
        assert_eq!(one, mesh_of(&data, d, [1.0; 3], 0.1, Some(t)));
    }
}

#[test]
fn thousands_of_small_random_fields_are_all_watertight() {
    // Small random grids hit every ambiguous configuration many times over.
    let d = [6usize, 6, 6];
    let mut state = 0x1234_5678_9abc_def0u64;
    for trial in 0..2000 {
        let mut data = Vec::new();
        for k in 0..d[2] {
            for j in 0..d[1] {
                for i in 0..d[0] {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    let border = i == 0
                        || j == 0
                        || k == 0
                        || i == d[0] - 1
                        || j == d[1] - 1
                        || k == d[2] - 1;
                    data.push(if border {
                        -1.0
                    } else {
                        (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5
                    });
                }
            }
        }
        let s = mesh_of(&data, d, [1.0; 3], 0.0, Some(1)).stats();
        assert!(
            s.watertight && s.consistently_oriented,
            "trial {trial}: {s:?}"
        );
    }
}

#[test]
fn every_pair_of_neighbouring_cube_configurations_is_crack_free() {
    // Two cells side by side have 12 corners: all 4096 above/below patterns cover every cube
    // configuration next to every compatible neighbour. Random magnitudes exercise both
    // outcomes of the asymptotic decider; a border below the level closes every surface.
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut rand = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        0.05 + (state >> 40) as f32 / (1u64 << 24) as f32
    };
    for axis in 0..3 {
        let mut d = [4usize, 4, 4];
        d[axis] = 5;
        for pattern in 0u32..4096 {
            for _ in 0..2 {
                let mut data = vec![-1.0f32; d[0] * d[1] * d[2]];
                let mut bit = 0;
                for k in 1..d[2] - 1 {
                    for j in 1..d[1] - 1 {
                        for i in 1..d[0] - 1 {
                            let above = pattern >> bit & 1 == 1;
                            bit += 1;
                            data[(k * d[1] + j) * d[0] + i] = if above { rand() } else { -rand() };
                        }
                    }
                }
                let s = mesh_of(&data, d, [1.0; 3], 0.0, Some(1)).stats();
                assert!(
                    s.watertight && s.consistently_oriented,
                    "axis {axis} pattern {pattern:#b}: {s:?}"
                );
                assert!(
                    pattern == 0 || s.volume > 0.0,
                    "axis {axis} pattern {pattern:#b}: inward"
                );
            }
        }
    }
}

/// Triangles as sorted triples of global vertex ids, rotated to start at the smallest id (so
/// orientation is kept).
fn canonical(mesh: &voxray_core::Mesh, ids: &[u64]) -> Vec<[u64; 3]> {
    let mut out: Vec<[u64; 3]> = mesh
        .triangles
        .iter()
        .map(|t| {
            let v = t.map(|i| ids[i as usize]);
            let r = (0..3).min_by_key(|&i| v[i]).unwrap();
            [v[r], v[(r + 1) % 3], v[(r + 2) % 3]]
        })
        .collect();
    out.sort_unstable();
    out
}

#[test]
fn bricks_weld_by_global_ids_into_the_whole_mesh() {
    use voxray_core::isosurface_brick;
    let d = [23usize, 19, 17];
    let mut data = Vec::new();
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                let (x, y, z) = (i as f32 - 11.0, j as f32 - 9.0, k as f32 - 8.0);
                data.push(
                    (x * 0.4).sin()
                        + (y * 0.5).cos()
                        + (z * 0.3).sin()
                        + 0.01 * ((i * 7 + j * 3 + k) % 5) as f32,
                );
            }
        }
    }
    let g = Geometry::new(
        [0.8, 1.0, 1.3],
        [2.0, 1.0, -3.0],
        Geometry::default().direction,
    )
    .unwrap();
    let grid = Grid::new(&data, d).unwrap();
    let s = IsoSettings {
        level: 0.4,
        exec: Exec::default(),
        ..Default::default()
    };
    let (whole, whole_ids) = isosurface_brick(&grid, &g, &s, [0; 3], [0; 3], d, d).unwrap();
    assert_eq!(whole, voxray_core::isosurface(&grid, &g, &s).unwrap());
    let want = canonical(&whole, &whole_ids);
    let position: std::collections::HashMap<u64, ([f64; 3], [f32; 3])> = whole_ids
        .iter()
        .enumerate()
        .map(|(n, &id)| (id, (whole.vertices[n], whole.normals[n])))
        .collect();
    for size in [[8usize, 7, 6], [1, 19, 17], [23, 2, 1], [5, 5, 5]] {
        let mut tris = Vec::new();
        for z0 in (0..d[2]).step_by(size[2]) {
            for y0 in (0..d[1]).step_by(size[1]) {
                for x0 in (0..d[0]).step_by(size[0]) {
                    let lo = [x0, y0, z0];
                    let hi = [0, 1, 2].map(|a| (lo[a] + size[a]).min(d[a]));
                    let off = lo.map(|v| v.saturating_sub(1));
                    let end = [0, 1, 2].map(|a| (hi[a] + 2).min(d[a]));
                    let bd = [0, 1, 2].map(|a| end[a] - off[a]);
                    let mut sub = Vec::new();
                    for k in off[2]..end[2] {
                        for j in off[1]..end[1] {
                            let row = (k * d[1] + j) * d[0];
                            sub.extend_from_slice(&data[row + off[0]..row + end[0]]);
                        }
                    }
                    let bg = Grid::new(&sub, bd).unwrap();
                    let (m, ids) = isosurface_brick(&bg, &g, &s, off, lo, hi, d).unwrap();
                    for (n, id) in ids.iter().enumerate() {
                        let (p, nrm) = position[id];
                        assert!(
                            (0..3).all(|a| (p[a] - m.vertices[n][a]).abs() < 1e-9),
                            "{size:?}"
                        );
                        assert_eq!(nrm, m.normals[n]);
                    }
                    tris.extend(canonical(&m, &ids));
                }
            }
        }
        tris.sort_unstable();
        assert_eq!(tris, want, "bricks {size:?}");
    }
}
