//! Every fast path against its plain counterpart, in one process, through `Exec`: the portable
//! kernels against the vector ones, the ray walk against the footprints, the clamped field
//! against the padded copy, for every mode, voxel type, interpolation and a few views. The
//! projections must agree to the bit (depths included); DVR within 2e-6, the rounding of its
//! eight-sample chunks' sums, which group the samples by the runs the traversal hands over.

use voxray_core::{
    choices, render, render_rgba, AnyVolume, Camera, Dvr, Exec, Geometry, Grid, Kernels, Lighting,
    Look, Mode, Prepared, RenderSettings, TransferFunction, Traversal, Volume, Voxel,
};

/// A field with structure (two blobs over a ramp, a ripple), scaled into each type's range.
fn field<T: Voxel>(d: [usize; 3], to: impl Fn(f64) -> T) -> Vec<T> {
    let mut out = Vec::with_capacity(d[0] * d[1] * d[2]);
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                let p = [i as f64, j as f64, k as f64];
                let blob = |c: [f64; 3], r: f64| {
                    (-(0..3).map(|a| (p[a] - c[a]).powi(2)).sum::<f64>() / (r * r)).exp()
                };
                let v = 0.7 * blob([12.0, 10.0, 9.0], 6.0)
                    + 0.5 * blob([25.0, 20.0, 15.0], 4.0)
                    + 0.05 * ((i * 7 + j * 3 + k * 5) % 11) as f64 / 11.0
                    + 0.002 * i as f64;
                out.push(to(v));
            }
        }
    }
    out
}

fn cameras() -> Vec<Camera> {
    let mut persp = Camera::orbit(-40.0, 15.0, 40, 36);
    persp.projection = voxray_core::Projection::Perspective { fov_deg: 40.0 };
    vec![
        Camera::orbit(30.0, 20.0, 40, 36),
        Camera::orbit(90.0, 0.0, 40, 36),
        Camera::orbit(0.0, -90.0, 40, 36),
        persp,
    ]
}

/// The ways to run a render: the default, each fast path off.
fn execs() -> Vec<Exec> {
    let plain = Exec::default();
    vec![
        Exec {
            kernels: Kernels::Portable,
            ..plain
        },
        Exec {
            traversal: Traversal::Walk,
            ..plain
        },
        Exec {
            traversal: Traversal::Footprints,
            ..plain
        },
        Exec {
            padded: false,
            ..plain
        },
        Exec {
            kernels: Kernels::Portable,
            traversal: Traversal::Walk,
            padded: false,
            ..plain
        },
    ]
}

fn check<T: Voxel>(name: &str, data: &[T], d: [usize; 3], hi: f32) {
    let g = Geometry::new(
        [1.0, 0.8, 1.6],
        [2.0, -1.0, 0.5],
        Geometry::default().direction,
    )
    .unwrap();
    let grid = Grid::new(data, d).unwrap();
    let tf = TransferFunction::from_points(&[
        (0.0, [0.0; 4]),
        (0.3 * hi, [0.9, 0.5, 0.2, 0.0]),
        (0.6 * hi, [0.3, 0.6, 1.0, 0.5]),
        (hi, [1.0, 1.0, 1.0, 0.9]),
    ])
    .unwrap();
    let looks = [
        Look::Dvr(Dvr::new(tf.clone(), 1.0)),
        Look::Dvr(Dvr {
            lighting: Some(Lighting::default()),
            ..Dvr::new(tf, 1.0)
        }),
        Look::Iso {
            level: 0.4 * hi,
            color: [1.0, 0.9, 0.8],
            lighting: Lighting::default(),
        },
    ];
    for cam in cameras() {
        for interpolation in [
            voxray_core::Interpolation::Trilinear,
            voxray_core::Interpolation::Nearest,
        ] {
            let settings = |mode, exec| RenderSettings {
                mode,
                interpolation,
                depth: matches!(mode, Mode::Mip | Mode::Minip),
                exec,
                ..Default::default()
            };
            // A fresh Prepared for each run, so that each keeps what its own options build.
            let run = |mode, exec| {
                let p = Prepared::new();
                let v = AnyVolume::from(Volume::new(grid, g).with_prepared(&p));
                render(&v, &cam, &settings(mode, exec)).unwrap()
            };
            for mode in [Mode::Xray, Mode::Mip, Mode::Minip, Mode::Average] {
                let want = run(mode, Exec::default());
                assert!(
                    want.values.iter().any(|&v| v != 0.0),
                    "{name} {mode:?}: empty"
                );
                for exec in execs() {
                    let got = run(mode, exec);
                    let what = format!("{name} {mode:?} {interpolation:?} {exec:?}");
                    assert_eq!(got.values, want.values, "{what}");
                    let bits = |d: &Option<Vec<f32>>| {
                        d.as_ref()
                            .map(|d| d.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
                    };
                    assert_eq!(bits(&got.depth), bits(&want.depth), "{what}");
                }
            }
            let shade = |look: &Look, exec| {
                let p = Prepared::new();
                let v = AnyVolume::from(Volume::new(grid, g).with_prepared(&p));
                render_rgba(&v, &cam, &settings(Mode::Mip, exec), look).unwrap()
            };
            for look in &looks {
                let want = shade(look, Exec::default());
                assert!(
                    want.rgba.iter().any(|&v| v > 0.1),
                    "{name}: empty colour render"
                );
                for exec in execs() {
                    let got = shade(look, exec);
                    let worst = got
                        .rgba
                        .iter()
                        .zip(&want.rgba)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0f32, f32::max);
                    assert!(
                        worst <= 2e-6,
                        "{name} {interpolation:?} {exec:?} {}: {worst}",
                        matches!(look, Look::Iso { .. })
                    );
                }
            }
        }
    }
}

#[test]
fn every_fast_path_renders_what_its_plain_counterpart_renders() {
    let d = [33usize, 29, 23];
    check("u8", &field(d, |v| (v * 250.0) as u8), d, 250.0);
    check("u16", &field(d, |v| (v * 60000.0) as u16), d, 60000.0);
    check(
        "i16",
        &field(d, |v| (v * 60000.0 - 30000.0) as i16),
        d,
        30000.0,
    );
    check("f32", &field(d, |v| v as f32), d, 1.0);
}

/// The plan says what it chose, and `Exec` forces each choice.
#[test]
fn the_plan_reports_its_choices_and_exec_forces_them() {
    let d = [20usize, 20, 20];
    let data = field(d, |v| (v * 250.0) as u8);
    let grid = Grid::new(&data, d).unwrap();
    let p = Prepared::new();
    let v = AnyVolume::from(Volume::new(grid, Geometry::default()).with_prepared(&p));
    let dvr = Look::Dvr(Dvr::new(
        TransferFunction::from_points(&[(0.0, [0.0; 4]), (255.0, [1.0; 4])]).unwrap(),
        1.0,
    ));
    let ortho = Camera::orbit(30.0, 20.0, 16, 16);
    let mut persp = ortho;
    persp.projection = voxray_core::Projection::Perspective { fov_deg: 30.0 };
    let mip = RenderSettings::default();
    let c = choices(&v, &ortho, &mip, None).unwrap();
    assert!(c.blocks && c.cell_bounds && c.kept && !c.padded);
    assert_eq!(c.traversal, Traversal::Footprints);
    assert_eq!(c.step, 0.5);
    assert_eq!(c.vector, voxray_core::cpu::has_avx2());
    assert_eq!(
        choices(&v, &persp, &mip, None).unwrap().traversal,
        Traversal::Walk
    );
    let walk = RenderSettings {
        exec: Exec {
            traversal: Traversal::Walk,
            kernels: Kernels::Portable,
            ..Exec::default()
        },
        ..mip
    };
    let c = choices(&v, &ortho, &walk, None).unwrap();
    assert!(c.traversal == Traversal::Walk && !c.vector);
    let c = choices(&v, &ortho, &mip, Some(&dvr)).unwrap();
    assert!(c.padded && !c.cell_bounds && c.traversal == Traversal::Footprints);
    let unpadded = RenderSettings {
        exec: Exec {
            padded: false,
            ..Exec::default()
        },
        ..mip
    };
    assert!(!choices(&v, &ortho, &unpadded, Some(&dvr)).unwrap().padded);
    let no_skip = RenderSettings {
        skipping: false,
        ..mip
    };
    let c = choices(&v, &ortho, &no_skip, None).unwrap();
    assert!(!c.blocks && !c.cell_bounds && c.traversal == Traversal::Walk);
}
