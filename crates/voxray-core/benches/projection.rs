//! Kernel benchmarks of the projection modes on a synthetic 128^3 field.

use criterion::{criterion_group, criterion_main, Criterion};
use voxray_core::{render, AnyVolume, Camera, Geometry, Grid, Mode, RenderSettings, Volume};

fn field(n: usize) -> Vec<u8> {
    let c = n as f32 / 2.0;
    let mut out = Vec::with_capacity(n * n * n);
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let r = ((i as f32 - c).powi(2) + (j as f32 - c).powi(2) + (k as f32 - c).powi(2))
                    .sqrt();
                out.push(if r < c * 0.8 {
                    (255.0 * (1.0 - r / c)) as u8
                } else {
                    0
                });
            }
        }
    }
    out
}

fn bench(c: &mut Criterion) {
    let n = 128;
    let data = field(n);
    let volume = AnyVolume::U8(Volume::new(
        Grid::new(&data, [n; 3]).unwrap(),
        Geometry::default(),
    ));
    let camera = Camera::orbit(30.0, 20.0, 256, 256);
    let mut group = c.benchmark_group("projection_128");
    group.sample_size(10);
    for mode in [Mode::Mip, Mode::Xray] {
        let settings = RenderSettings {
            mode,
            ..Default::default()
        };
        group.bench_function(format!("{mode:?}"), |b| {
            b.iter(|| render(&volume, &camera, &settings).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
