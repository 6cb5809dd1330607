//! Time marching cubes on a raw uint8 volume:
//! `cargo run --release --example time_mc -- FILE NX NY NZ LEVEL THREADS`.
//! A profiling aid (`benchmarks/bench_geometry.py` is the real benchmark).

use std::time::Instant;
use voxray_core::{isosurface, Geometry, Grid, IsoSettings};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 7 {
        eprintln!("usage: time_mc FILE NX NY NZ LEVEL THREADS");
        std::process::exit(2);
    }
    let data = std::fs::read(&a[1]).expect("read the raw file");
    let dims = [2, 3, 4].map(|i| a[i].parse().unwrap());
    let grid = Grid::new(&data, dims).expect("dims match the file");
    let settings = IsoSettings {
        level: a[5].parse().unwrap(),
        threads: a[6].parse().ok(),
    };
    let mut times = Vec::new();
    let mut tris = 0;
    let mut sum = 0u64;
    for _ in 0..5 {
        let t = Instant::now();
        let mesh = isosurface(&grid, &Geometry::default(), &settings).unwrap();
        times.push(t.elapsed().as_secs_f64());
        tris = mesh.triangles.len();
        // An order-sensitive checksum of the mesh, to see that a change left it the same.
        sum = 0;
        for (n, t) in mesh.triangles.iter().enumerate() {
            sum = sum.wrapping_mul(31).wrapping_add(
                (t[0] ^ t[1].rotate_left(11) ^ t[2].rotate_left(22)) as u64 + n as u64,
            );
        }
        for v in &mesh.vertices {
            sum = sum.wrapping_mul(31).wrapping_add(
                v[0].to_bits() ^ v[1].to_bits().rotate_left(7) ^ v[2].to_bits().rotate_left(13),
            );
        }
        for v in &mesh.normals {
            sum = sum.wrapping_mul(31).wrapping_add(
                (v[0].to_bits() ^ v[1].to_bits().rotate_left(7) ^ v[2].to_bits().rotate_left(13))
                    as u64,
            );
        }
    }
    times.sort_by(f64::total_cmp);
    println!(
        "median {:.1} ms, min {:.1} ms, {tris} triangles, checksum {sum:x}",
        times[2] * 1e3,
        times[0] * 1e3
    );
}
