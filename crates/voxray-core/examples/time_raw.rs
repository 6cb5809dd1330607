//! Time one projection of a raw uint8 volume: `cargo run --release --example time_raw -- FILE NX NY NZ MODE THREADS`.
//! A profiling aid for the kernels (criterion benches are in `benches/`).

use std::time::Instant;

use voxray_core::{render, AnyVolume, Camera, Exec, Geometry, Grid, Mode, RenderSettings, Volume};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 7 {
        eprintln!("usage: time_raw FILE NX NY NZ MODE THREADS");
        std::process::exit(2);
    }
    let data = std::fs::read(&a[1]).expect("read the raw file");
    let dims = [
        a[2].parse().unwrap(),
        a[3].parse().unwrap(),
        a[4].parse().unwrap(),
    ];
    let grid = Grid::new(&data, dims).expect("dims match the file");
    let volume = AnyVolume::U8(Volume::new(grid, Geometry::default()));
    let mode = Mode::parse(&a[5]).unwrap();
    let threads = a[6].parse().ok();
    let side: usize = std::env::var("SIDE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(512);
    let camera = Camera::orbit(30.0, 20.0, side, side);
    let skipping = std::env::var("SKIP").map_or(true, |v| v != "0");
    let settings = RenderSettings {
        mode,
        exec: Exec {
            threads,
            ..Default::default()
        },
        skipping,
        ..Default::default()
    };
    let mut times = Vec::new();
    for _ in 0..5 {
        let t = Instant::now();
        let img = render(&volume, &camera, &settings).unwrap();
        times.push(t.elapsed().as_secs_f64());
        std::hint::black_box(img);
    }
    times.sort_by(f64::total_cmp);
    println!(
        "{mode:?}: median {:.1} ms, min {:.1} ms",
        times[2] * 1e3,
        times[0] * 1e3
    );
}
