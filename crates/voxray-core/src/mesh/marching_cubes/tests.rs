//! The vector kernels of marching cubes against the scalar code, and every kernel level's mesh.

use super::*;
use crate::mesh::edge_vertices::LANES;

/// The vector kernel gives every interior vertex to the bit of the one-vertex code, under
/// a skewed geometry, for each integer voxel type.
fn vector_vertices_equal_scalar<T: Voxel>(make: impl Fn(u64) -> T) {
    if !crate::cpu::test_can_run("avx2", crate::cpu::has_avx2()) {
        return;
    }
    let dims = [11usize, 9, 7];
    let data: Vec<T> = (0..dims.iter().product::<usize>() as u64)
        .map(make)
        .collect();
    let grid = Grid::new(&data, dims).unwrap();
    let (c, s) = (0.8f64, 0.6f64);
    let g = Geometry::new(
        [0.7, 1.3, 2.1],
        [-4.0, 2.5, 10.0],
        [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
    )
    .unwrap();
    let levels = [data[5].to_f32() + 0.25, data[40].to_f32() - 0.5];
    let mut compared = 0;
    for level in levels {
        let ctx = Ctx::new(
            &grid,
            &g,
            level,
            [3, 1, 2],
            [20, 20, 20],
            ([0; 3], dims),
            Kernels::Auto,
        );
        let m = ctx.edge_maths();
        for axis in 0..3 {
            for k in 1..dims[2] - 1 {
                for j in 1..dims[1] - 1 {
                    let xs: Vec<usize> = (1..dims[0] - 1)
                        .filter(|&x| m.interior([x, j, k], axis))
                        .collect();
                    // Batches of every size from one to eight lanes, across rows and
                    // axes.
                    let n = 1 + (j + k + axis) % LANES;
                    for some in xs.chunks(n) {
                        let mut batch = Batch::new();
                        for (l, &x) in some.iter().enumerate() {
                            // Every other lane takes the next axis's edge at the point.
                            let a = if l % 2 == 1 && m.interior([x, j, k], (axis + 1) % 3) {
                                (axis + 1) % 3
                            } else {
                                axis
                            };
                            batch.push([x, j, k], a, x + (k * dims[1] + j) * dims[0]);
                        }
                        let edges: Vec<_> = batch.edges().collect();
                        let mut pos = vec![MaybeUninit::uninit(); some.len()];
                        let mut nrm = vec![MaybeUninit::uninit(); some.len()];
                        let slots = VertexSlots {
                            positions: &mut pos,
                            normals: &mut nrm,
                        };
                        assert!(m.usable());
                        // SAFETY: AVX2 was checked above, and the grid is usable.
                        assert!(unsafe { m.vertices8(&batch, slots) });
                        for (l, &(p, a)) in edges.iter().enumerate() {
                            // SAFETY: `vertices8` wrote every slot, as it returned true.
                            let got = unsafe { (pos[l].assume_init(), nrm[l].assume_init()) };
                            let want = ctx.vertex(p, a);
                            let bits = |v: ([f64; 3], [f32; 3])| {
                                (v.0.map(f64::to_bits), v.1.map(f32::to_bits))
                            };
                            assert_eq!(bits(got), bits(want), "{p:?} {a}");
                            compared += 1;
                        }
                    }
                    // An edge that is not interior is refused, and nothing written.
                    let mut pos = vec![MaybeUninit::uninit(); 1];
                    let mut nrm = vec![MaybeUninit::uninit(); 1];
                    let slots = VertexSlots {
                        positions: &mut pos,
                        normals: &mut nrm,
                    };
                    let mut edge = Batch::new();
                    let x = dims[0] - 1;
                    edge.push([x, j, k], axis, x + (k * dims[1] + j) * dims[0]);
                    // SAFETY: as above.
                    assert!(!unsafe { m.vertices8(&edge, slots) });
                }
            }
        }
    }
    assert!(compared > 500, "{compared}");
}

/// The vertex kernel, on batches of every length from one to eight edges taken from an edge
/// list across rows and axes, gives every interior vertex to the bit of the one-vertex code,
/// and refuses a batch with an edge that is not interior.
fn listed_vertices_equal_scalar<T: Voxel>(make: impl Fn(u64) -> T) {
    if !crate::cpu::test_can_run("avx2", crate::cpu::has_avx2()) {
        return;
    }
    let dims = [13usize, 9, 8];
    let data: Vec<T> = (0..dims.iter().product::<usize>() as u64)
        .map(make)
        .collect();
    let grid = Grid::new(&data, dims).unwrap();
    let (c, s) = (0.6f64, 0.8f64);
    let g = Geometry::new(
        [1.1, 0.4, 2.7],
        [3.0, -7.5, 1.0],
        [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
    )
    .unwrap();
    let at = |[x, j, k]: [usize; 3]| x + (k * dims[1] + j) * dims[0];
    let mut compared = 0;
    for level in [data[7].to_f32() + 0.25, data[50].to_f32() - 0.5] {
        let ctx = Ctx::new(
            &grid,
            &g,
            level,
            [2, 0, 5],
            [30, 30, 30],
            ([0; 3], dims),
            Kernels::Auto,
        );
        let m = ctx.edge_maths();
        // Every interior edge, axis after axis, row after row.
        let mut edges = Vec::new();
        for axis in 0..3 {
            for k in 1..dims[2] - 1 {
                for j in 1..dims[1] - 1 {
                    for x in 1..dims[0] - 1 {
                        if m.interior([x, j, k], axis) {
                            edges.push(([x, j, k], axis));
                        }
                    }
                }
            }
        }
        let mut start = 0;
        for n in (1..=LANES).cycle() {
            if start + n > edges.len() {
                break;
            }
            let some = &edges[start..start + n];
            start += n;
            // Listed after a few edges of another list, as in a slab's list.
            let mut list = EdgeList::new();
            list.reset(64);
            for &(p, axis) in edges[..3].iter().chain(some) {
                list.push(p, axis, at(p));
            }
            let mut pos = vec![MaybeUninit::uninit(); n];
            let mut nrm = vec![MaybeUninit::uninit(); n];
            let slots = VertexSlots {
                positions: &mut pos,
                normals: &mut nrm,
            };
            assert!(m.usable());
            // SAFETY: the CPU features were checked above, and the grid is usable.
            assert!(
                unsafe { m.vertices8(&list.batch(3, n), slots) },
                "{n} edges from {start}"
            );
            for (l, &(p, axis)) in some.iter().enumerate() {
                // SAFETY: `vertices8` wrote every slot, as it returned true.
                let got = unsafe { (pos[l].assume_init(), nrm[l].assume_init()) };
                let bits = |v: ([f64; 3], [f32; 3])| (v.0.map(f64::to_bits), v.1.map(f32::to_bits));
                assert_eq!(bits(got), bits(ctx.vertex(p, axis)), "{p:?} {axis}");
                compared += 1;
            }
        }
        // An edge on the grid's side among interior ones is refused, nothing written.
        let sides = [
            ([0, 3, 3], 1),
            ([dims[0] - 2, 3, 3], 0),
            ([4, dims[1] - 2, 3], 1),
            ([4, 3, dims[2] - 2], 2),
        ];
        for (side, axis) in sides {
            let mut list = EdgeList::new();
            list.reset(16);
            for &(p, axis) in &edges[..5] {
                list.push(p, axis, at(p));
            }
            list.push(side, axis, at(side));
            let mut pos = vec![MaybeUninit::uninit(); 6];
            let mut nrm = vec![MaybeUninit::uninit(); 6];
            let slots = VertexSlots {
                positions: &mut pos,
                normals: &mut nrm,
            };
            assert!(!m.interior(side, axis));
            // SAFETY: as above.
            assert!(
                !unsafe { m.vertices8(&list.batch(0, 6), slots) },
                "{side:?} {axis}"
            );
        }
    }
    assert!(compared > 1000, "{compared}");
}

#[test]
fn listed_vertices_equal_scalar_for_integer_voxels() {
    listed_vertices_equal_scalar(|i| ((i * 37 + 11) % 251) as u8);
    listed_vertices_equal_scalar(|i| ((i * 7919 + 3) % 65521) as u16);
    listed_vertices_equal_scalar(|i| (((i * 7919 + 3) % 65521) as u16 as i16).wrapping_sub(3));
}

/// The mesh of `data` with and without the AVX-512 kernels, the same to the bit.
fn wide_equals_narrow<T: Voxel>(data: &[T], dims: [usize; 3], level: f32) -> usize {
    let grid = Grid::new(data, dims).unwrap();
    let g = Geometry::new(
        [0.7, 1.3, 2.1],
        [-4.0, 2.5, 10.0],
        Geometry::default().direction,
    )
    .unwrap();
    let cells = ([0; 3], [dims[0] - 1, dims[1] - 1, dims[2] - 1]);
    let ctx = |kernels| Ctx::new(&grid, &g, level, [0; 3], dims, cells, kernels);
    let (a, ids_a) = ctx(Kernels::Auto).run(&Exec::threads(2)).unwrap();
    for kernels in [Kernels::Avx2, Kernels::Portable] {
        let (b, ids_b) = ctx(kernels).run(&Exec::threads(2)).unwrap();
        assert_eq!(a, b, "level {level}, {kernels:?}");
        assert_eq!(ids_a, ids_b);
    }
    a.triangles.len()
}

#[test]
fn every_kernel_level_gives_the_same_mesh() {
    // Where the CPU lacks AVX-512 (or AVX2), the levels it lacks fall back to the ones it
    // has: the comparison still covers the rest.
    crate::cpu::test_can_run("avx512", crate::cpu::has_avx512());
    // Noise (every case, many ambiguous faces, cells at x = 63 and 64 of a word) and a
    // smooth ball, in rows of 130 voxels (three words, the last partial).
    let dims = [130usize, 7, 19];
    let n = dims.iter().product::<usize>();
    let mut seed = 5u64;
    let noise: Vec<u8> = (0..n)
        .map(|_| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed % 256) as u8
        })
        .collect();
    let ball: Vec<u16> = (0..n)
        .map(|i| {
            let (x, y, z) = (i % dims[0], i / dims[0] % dims[1], i / dims[0] / dims[1]);
            let d2 = (x as f64 - 64.0).powi(2)
                + (3.0 * (y as f64 - 3.0)).powi(2)
                + (z as f64 - 9.0).powi(2);
            (1000.0 - 60.0 * d2.sqrt()).max(0.0) as u16
        })
        .collect();
    let mut triangles = 0;
    for level in [40.5, 127.5, 200.0] {
        triangles += wide_equals_narrow(&noise, dims, level);
    }
    triangles += wide_equals_narrow(&ball, dims, 500.0);
    let floats: Vec<f32> = noise.iter().map(|&v| v as f32 * 0.5 - 3.0).collect();
    triangles += wide_equals_narrow(&floats, dims, 10.25);
    assert!(triangles > 50_000, "{triangles}");
}

#[test]
fn vector_vertices_equal_scalar_for_integer_voxels() {
    vector_vertices_equal_scalar(|i| ((i * 37 + 11) % 251) as u8);
    vector_vertices_equal_scalar(|i| ((i * 7919 + 3) % 65521) as u16);
    vector_vertices_equal_scalar(|i| (((i * 7919 + 3) % 65521) as u16 as i16).wrapping_sub(3));
}
