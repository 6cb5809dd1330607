//! Time marching cubes on a raw uint8 volume:
//! `cargo run --release --example time_mc -- FILE NX NY NZ LEVEL THREADS`.
//! A profiling aid (`benchmarks/bench_geometry.py` is the real benchmark).

use std::time::Instant;

use voxray_core::{isosurface, Exec, Geometry, Grid, IsoSettings};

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
        exec: Exec {
            threads: a[6].parse().ok(),
            ..Default::default()
        },
        ..Default::default()
    };
    let mut times = Vec::new();
    let mut tris = 0;
    let mut sum = 0u64;
    let reps: usize = std::env::var("REPS")
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(5);
    // SLEEP_MS idles between runs, as a caller doing other work would.
    let sleep: u64 = std::env::var("SLEEP_MS")
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(0);
    // EVICT_MB writes that many megabytes between runs, as another program would, so that
    // the volume and the output buffers are no longer in cache.
    let evict: usize = std::env::var("EVICT_MB")
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(0);
    let mut junk = vec![0u8; evict << 20];
    for rep in 0..reps {
        std::thread::sleep(std::time::Duration::from_millis(sleep));
        junk.iter_mut().for_each(|b| *b = b.wrapping_add(rep as u8));
        let t = Instant::now();
        let mesh = isosurface(&grid, &Geometry::default(), &settings).unwrap();
        times.push(t.elapsed().as_secs_f64());
        // MERGE=1 also times the merge of coincident vertices, as the Python binding runs it.
        if std::env::var("MERGE").is_ok_and(|m| m == "1") {
            let copy = mesh.clone();
            let t = Instant::now();
            let n = mesh.vertices.len();
            let merged = settings
                .exec
                .run(|| voxray_core::merge_at_voxels(copy, &Geometry::default()))
                .unwrap();
            eprintln!(
                "merge {:.1} ms, {n} -> {} vertices",
                t.elapsed().as_secs_f64() * 1e3,
                merged.vertices.len()
            );
        }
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
    std::hint::black_box(&junk);
    times.sort_by(f64::total_cmp);
    let mesh = isosurface(&grid, &Geometry::default(), &settings).unwrap();
    println!(
        "median {:.1} ms, min {:.1} ms, {tris} triangles, checksum {sum:x}, as a set {:x}",
        times[times.len() / 2] * 1e3,
        times[0] * 1e3,
        set_checksum(&mesh)
    );
}

/// A checksum of the mesh that ignores the order of vertices and triangles (each triangle
/// keeps its orientation): to see that a renumbering left the surface the same.
fn set_checksum(mesh: &voxray_core::Mesh) -> u64 {
    let key = |i: u32| {
        let (v, n) = (mesh.vertices[i as usize], mesh.normals[i as usize]);
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        for b in v
            .map(f64::to_bits)
            .into_iter()
            .chain(n.map(|x| x.to_bits() as u64))
        {
            h = (h ^ b).wrapping_mul(0x100_0000_01b3);
        }
        h
    };
    let mut tris: Vec<[u64; 3]> = mesh
        .triangles
        .iter()
        .map(|t| {
            let k = t.map(key);
            let r = (0..3).min_by_key(|&r| k[r]).unwrap_or(0);
            [k[r], k[(r + 1) % 3], k[(r + 2) % 3]]
        })
        .collect();
    tris.sort_unstable();
    let mut h = mesh.vertices.len() as u64;
    for t in tris {
        for k in t {
            h = h.wrapping_mul(31).wrapping_add(k);
        }
    }
    h
}
