//! Time DVR of a raw uint8 volume with the benchmark's transfer functions:
//! `cargo run --release --example time_dvr -- FILE NX NY NZ (opaque|faint) (shade|flat) THREADS`
//! (env: REPS, SKIP=0, EARLY=0, SIDE, PREPARED=0).
//! A profiling aid for the colour kernels (`benchmarks/bench_dvr.py` is the real benchmark).

use std::time::Instant;

use voxray_core::{
    render_rgba, AnyVolume, Camera, Dvr, Exec, Geometry, Grid, Lighting, Look, Prepared,
    RenderSettings, TransferFunction, Volume,
};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 8 {
        eprintln!("usage: time_dvr FILE NX NY NZ (opaque|faint) (shade|flat) THREADS");
        std::process::exit(2);
    }
    let data = std::fs::read(&a[1]).expect("read the raw file");
    let dims = [2, 3, 4].map(|i| a[i].parse().unwrap());
    let grid = Grid::new(&data, dims).expect("dims match the file");
    // PREPARED=0: every render builds its own skipping bricks, as before volumes kept them.
    let prepared = Prepared::new();
    let volume = Volume::new(grid, Geometry::default());
    let volume = AnyVolume::U8(if std::env::var("PREPARED").is_ok_and(|v| v == "0") {
        volume
    } else {
        volume.with_prepared(&prepared)
    });
    let scale = if a[5] == "faint" { 0.02 / 0.9 } else { 1.0 };
    let points = [
        (0.0, [0.0, 0.0, 0.0, 0.0]),
        (70.0, [0.0, 0.0, 0.0, 0.0]),
        (90.0, [0.8, 0.5, 0.3, 0.3 * scale]),
        (160.0, [0.9, 0.8, 0.7, 0.6 * scale]),
        (255.0, [1.0, 1.0, 1.0, 0.9 * scale]),
    ];
    let tf = TransferFunction::from_points(&points).unwrap();
    let mut dvr = Dvr::new(tf, 1.0);
    if a[6] == "shade" {
        dvr.lighting = Some(Lighting {
            ambient: 0.2,
            diffuse: 0.7,
            specular: 0.3,
            shininess: 40.0,
            direction: None,
        });
    }
    if std::env::var("EARLY").is_ok_and(|v| v == "0") {
        dvr.early_stop = 1.0;
    }
    let side: usize = std::env::var("SIDE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(512);
    let camera = Camera::orbit(30.0, 20.0, side, side);
    let settings = RenderSettings {
        exec: Exec {
            threads: a[7].parse().ok(),
            ..Default::default()
        },
        step: Some(0.5),
        skipping: std::env::var("SKIP").map_or(true, |v| v != "0"),
        ..Default::default()
    };
    let look = Look::Dvr(dvr);
    let reps: usize = std::env::var("REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(7);
    let mut times = Vec::new();
    let mut sum = 0.0f64;
    for _ in 0..reps {
        let t = Instant::now();
        let img = render_rgba(&volume, &camera, &settings, &look).unwrap();
        times.push(t.elapsed().as_secs_f64());
        sum = img.rgba.iter().map(|&v| v as f64).sum();
    }
    times.sort_by(f64::total_cmp);
    println!(
        "{} {}: median {:.1} ms, min {:.1} ms (checksum {sum:.3})",
        a[5],
        a[6],
        times[reps / 2] * 1e3,
        times[0] * 1e3
    );
}
