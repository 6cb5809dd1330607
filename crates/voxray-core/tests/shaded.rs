//! DVR and the ray-cast isosurface against analytic answers.

use glam::DVec3;
use voxray_core::{
    isosurface, render_mesh, render_rgba, AnyVolume, Camera, Dvr, Exec, Geometry, Grid,
    IsoSettings, Lighting, Look, Prepared, RenderSettings, Shading, TransferFunction, Volume,
};

fn dvr(a: f32, back_to_front: bool) -> Look {
    Look::Dvr(Dvr {
        early_stop: 1.0,
        back_to_front,
        ..Dvr::new(
            TransferFunction::from_points(&[
                (0.0, [1.0, 1.0, 1.0, 0.0]),
                (1.0, [1.0, 0.5, 0.25, a]),
            ])
            .unwrap(),
            1.0,
        )
    })
}

#[test]
fn beer_lambert_through_a_uniform_slab() {
    // A constant block 12 voxels thick along z: transmittance (1 - a)^(12 / reference_step).
    let d = [10usize, 10, 12];
    let data = vec![1.0f32; 10 * 10 * 12];
    let sp = [1.0, 1.0, 0.5];
    let g = Geometry::new(sp, [0.0; 3], Geometry::default().direction).unwrap();
    let v = AnyVolume::F32(Volume::new(Grid::new(&data, d).unwrap(), g));
    let a = 0.1f32;
    for step in [0.25, 0.1, 0.37] {
        let s = RenderSettings {
            step: Some(step),
            ..Default::default()
        };
        let img = render_rgba(&v, &Camera::orbit(0.0, 0.0, 16, 16), &s, &dvr(a, false)).unwrap();
        let alpha = img.rgba[(8 * 16 + 8) * 4 + 3];
        let want = 1.0 - (1.0 - a).powf(12.0 * 0.5);
        assert!(
            (alpha - want).abs() < 1e-5,
            "step {step}: {alpha} vs {want}"
        );
        // Premultiplied: the colour channels scale with alpha.
        assert!((img.rgba[(8 * 16 + 8) * 4 + 1] - 0.5 * alpha).abs() < 1e-5);
    }
}

fn blob() -> (Vec<f32>, [usize; 3]) {
    let d = [30usize, 28, 26];
    let mut data = Vec::new();
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                let p = DVec3::new(i as f64, j as f64, k as f64) - DVec3::new(14.5, 13.5, 12.5);
                data.push(
                    (-(p.length_squared()) / 40.0).exp() as f32
                        + 0.1 * ((i * 7 + j * 3 + k) % 5) as f32 / 5.0,
                );
            }
        }
    }
    (data, d)
}

#[test]
fn front_to_back_equals_back_to_front_and_step_halving_converges() {
    let (data, d) = blob();
    let v = AnyVolume::F32(Volume::new(
        Grid::new(&data, d).unwrap(),
        Geometry::default(),
    ));
    let cam = Camera::orbit(30.0, 20.0, 40, 36);
    let s = RenderSettings {
        step: Some(0.5),
        ..Default::default()
    };
    let f = render_rgba(&v, &cam, &s, &dvr(0.2, false)).unwrap();
    let b = render_rgba(&v, &cam, &s, &dvr(0.2, true)).unwrap();
    for (x, y) in f.rgba.iter().zip(&b.rgba) {
        assert!((x - y).abs() < 1e-5, "{x} vs {y}");
    }
    // Opacity correction: finer steps approach a limit, each halving closer.
    let at = |step: f64| {
        render_rgba(
            &v,
            &cam,
            &RenderSettings {
                step: Some(step),
                ..Default::default()
            },
            &dvr(0.2, false),
        )
        .unwrap()
        .rgba
    };
    let fine = at(0.05);
    let err = |img: &[f32]| {
        img.iter()
            .zip(&fine)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max)
    };
    let (e1, e2, e3) = (err(&at(0.8)), err(&at(0.4)), err(&at(0.2)));
    assert!(e1 > e2 && e2 > e3 && e3 < 0.02, "{e1} {e2} {e3}");
}

#[test]
fn iso_sphere_depth_silhouette_and_the_mesh_agree() {
    let (n, c, r) = (40usize, 19.5, 13.0);
    let mut data = Vec::new();
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                data.push(
                    (r - (DVec3::new(i as f64, j as f64, k as f64) - DVec3::splat(c)).length())
                        as f32,
                );
            }
        }
    }
    let g = Geometry::default();
    let grid = Grid::new(&data, [n; 3]).unwrap();
    let v = AnyVolume::F32(Volume::new(grid, g));
    let look = Look::Iso {
        level: 0.0,
        color: [1.0, 1.0, 1.0],
        lighting: Lighting::default(),
    };
    let cam = Camera::orbit(25.0, -35.0, 64, 64);
    let img = render_rgba(
        &v,
        &cam,
        &RenderSettings {
            step: Some(0.5),
            ..Default::default()
        },
        &look,
    )
    .unwrap();
    let rc = img.camera;
    let mesh = isosurface(
        &grid,
        &g,
        &IsoSettings {
            level: 0.0,
            exec: Exec::default(),
            ..Default::default()
        },
    )
    .unwrap();
    let pic = render_mesh(&mesh, &rc, &Shading::default(), &Exec::default()).unwrap();
    let mut differ = 0;
    for row in 0..64 {
        for col in 0..64 {
            let p = row * 64 + col;
            let ray = rc.ray(row as f64, col as f64);
            let w = DVec3::splat(c) - ray.origin;
            let along = w.dot(ray.dir);
            let dist2 = w.length_squared() - along * along;
            let hit = img.rgba[p * 4 + 3] > 0.0;
            if dist2 < (r - 1.0).powi(2) {
                assert!(hit);
                let t = along - (r * r - dist2).sqrt();
                assert!(
                    (img.depth[p] as f64 - t).abs() < 0.05,
                    "depth {} vs {t}",
                    img.depth[p]
                );
            } else if dist2 > (r + 1.0).powi(2) {
                assert!(!hit);
            }
            if hit != (pic.rgba[p * 4 + 3] > 0.0) {
                differ += 1;
                // Only at the rim: within a pixel of the silhouette.
                assert!(
                    (dist2.sqrt() - r).abs() < rc.pixel * 1.5,
                    "pixel {row},{col}"
                );
            }
        }
    }
    assert!(differ < 40, "{differ} pixels differ");
}

#[test]
fn dvr_skipping_leaves_the_picture_unchanged_within_rounding() {
    // Mostly empty, with values the transfer function leaves transparent, and a NaN.
    let d = [70usize, 60, 50];
    let mut data = vec![0.05f32; d[0] * d[1] * d[2]];
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                if (i / 9 + j / 7 + k / 11) % 4 == 0 {
                    data[(k * d[1] + j) * d[0] + i] =
                        0.2 + ((i * 13 + j * 7 + k * 3) % 17) as f32 / 20.0;
                }
            }
        }
    }
    data[(25 * d[1] + 30) * d[0] + 35] = f32::NAN;
    let v = AnyVolume::F32(Volume::new(
        Grid::new(&data, d).unwrap(),
        Geometry::default(),
    ));
    let tf = TransferFunction::from_points(&[
        (0.1, [0.0; 4]),
        (0.3, [1.0, 0.6, 0.2, 0.3]),
        (1.0, [1.0, 1.0, 1.0, 0.8]),
    ])
    .unwrap();
    for lighting in [None, Some(Lighting::default())] {
        for early_stop in [0.99, 1.0] {
            let look = Look::Dvr(Dvr {
                early_stop,
                lighting,
                ..Dvr::new(tf.clone(), 1.0)
            });
            for cam in [
                Camera::orbit(0.0, 0.0, 48, 40),
                Camera::orbit(33.0, -47.0, 48, 40),
            ] {
                let on = RenderSettings {
                    step: Some(0.5),
                    ..Default::default()
                };
                let off = RenderSettings {
                    skipping: false,
                    ..on
                };
                let (a, b) = (
                    render_rgba(&v, &cam, &on, &look).unwrap(),
                    render_rgba(&v, &cam, &off, &look).unwrap(),
                );
                // Skipped samples add exactly nothing; only the grouping of the eight-sample
                // chunks' sums (which follow the runs of visible bricks) differs in rounding.
                let worst = a
                    .rgba
                    .iter()
                    .zip(&b.rgba)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0f32, f32::max);
                assert!(worst <= 1e-5, "skipping moved a channel by {worst}");
                assert!(a.rgba.iter().any(|&x| x > 0.2), "the picture is not empty");
                let bits = |i: &voxray_core::RgbaImage| {
                    i.depth.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
                };
                assert_eq!(bits(&a), bits(&b));
            }
        }
    }
}

#[test]
fn a_ray_stopped_below_one_half_has_no_depth() {
    // Each sample lets 0.75 through: the opacity goes 0.25, 0.44, 0.58, ... A stopping
    // opacity of 0.3 stops the rays at their second sample, before they reach one half
    // (which the third would, in the same chunk), so no pixel has a depth.
    let d = [24usize, 24, 24];
    let data = vec![1.0f32; d[0] * d[1] * d[2]];
    let v = AnyVolume::F32(Volume::new(
        Grid::new(&data, d).unwrap(),
        Geometry::default(),
    ));
    let a = 1.0 - 0.75f32 * 0.75; // per reference step (1); samples are half a step long
    let tf =
        TransferFunction::from_points(&[(0.0, [1.0, 1.0, 1.0, 0.0]), (1.0, [1.0, 1.0, 1.0, a])])
            .unwrap();
    let look = Look::Dvr(Dvr {
        early_stop: 0.3,
        ..Dvr::new(tf, 1.0)
    });
    let settings = RenderSettings {
        step: Some(0.5),
        ..Default::default()
    };
    let img = render_rgba(&v, &Camera::orbit(0.0, 0.0, 16, 16), &settings, &look).unwrap();
    let centre = 8 * 16 + 8;
    let alpha = img.rgba[centre * 4 + 3];
    assert!((0.3..0.5).contains(&alpha), "alpha {alpha}");
    assert!(
        img.depth.iter().all(|d| d.is_nan()),
        "a pixel got a depth: {:?}",
        img.depth[centre]
    );
}

#[test]
fn dvr_through_the_padded_copy_equals_the_clamped_field() {
    // A u8 volume whose material reaches every face (and corner), where the kept volume's
    // padded copy stands in for the clamped reads: rays that enter or leave through material,
    // samples and central differences within a voxel of a face.
    let d = [41usize, 36, 29];
    let mut data = vec![0u8; d[0] * d[1] * d[2]];
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                let wave =
                    ((i as f32 * 0.41).sin() + (j as f32 * 0.29).cos() + k as f32 * 0.07) * 60.0;
                let face =
                    i == 0 || j == 0 || k == 0 || i == d[0] - 1 || j == d[1] - 1 || k == d[2] - 1;
                // Faces of varying material, so that a copy that repeated the wrong voxel
                // would show.
                let v = if face {
                    130.0 + ((i * 3 + j * 5 + k * 7) % 120) as f32
                } else {
                    90.0 + wave
                };
                data[(k * d[1] + j) * d[0] + i] = v.clamp(0.0, 255.0) as u8;
            }
        }
    }
    let grid = Grid::new(&data, d).unwrap();
    let prepared = Prepared::new();
    let kept = AnyVolume::U8(Volume::new(grid, Geometry::default()).with_prepared(&prepared));
    let plain = AnyVolume::U8(Volume::new(grid, Geometry::default()));
    let tf = |peak: f32| {
        TransferFunction::from_points(&[
            (60.0, [0.0; 4]),
            (120.0, [1.0, 0.6, 0.2, 0.4 * peak]),
            (255.0, [1.0, 1.0, 1.0, peak]),
        ])
        .unwrap()
    };
    let mut seen_lit = false;
    for peak in [0.9, 0.02] {
        for lighting in [None, Some(Lighting::default())] {
            let look = Look::Dvr(Dvr {
                lighting,
                ..Dvr::new(tf(peak), 1.0)
            });
            for cam in [
                Camera::orbit(30.0, 20.0, 64, 56),
                Camera::orbit(-140.0, 65.0, 64, 56),
            ] {
                let settings = RenderSettings {
                    step: Some(0.5),
                    ..Default::default()
                };
                let (a, b) = (
                    render_rgba(&kept, &cam, &settings, &look).unwrap(),
                    render_rgba(&plain, &cam, &settings, &look).unwrap(),
                );
                let worst = a
                    .rgba
                    .iter()
                    .zip(&b.rgba)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0f32, f32::max);
                // Unlit, only the positions' rounding differs (they shift by the padding in
                // f32). Lit, the differences at a face differ too: the clamped form takes two
                // trilinear values of about 200 and subtracts them (rounding of about 1e-5 in
                // the gradient), the padded one the voxels' differences, exact for u8; the
                // specular power magnifies that where the gradient is small.
                // (2e-6 unlit: sample by sample, without AVX2 or with `VOXRAY_SIMD=0`, the
                // rounding reaches 1.1e-6.)
                let bound = if lighting.is_some() { 1e-4 } else { 2e-6 };
                assert!(
                    worst <= bound,
                    "the padded copy moved a channel by {worst} (peak {peak}, lit {})",
                    lighting.is_some()
                );
                assert!(a.rgba.iter().any(|&x| x > 0.1), "the picture is not empty");
                seen_lit |= lighting.is_some();
            }
        }
    }
    assert!(
        seen_lit && prepared.is_built(),
        "the kept volume rendered through its bricks"
    );
}

#[test]
fn iso_skipping_leaves_the_picture_unchanged() {
    let (data, d) = blob();
    let v = AnyVolume::F32(Volume::new(
        Grid::new(&data, d).unwrap(),
        Geometry::default(),
    ));
    for level in [0.3f32, 0.75] {
        let look = Look::Iso {
            level,
            color: [1.0, 0.8, 0.6],
            lighting: Lighting::default(),
        };
        for cam in [
            Camera::orbit(0.0, 0.0, 40, 36),
            Camera::orbit(-40.0, 30.0, 40, 36),
        ] {
            let on = RenderSettings {
                step: Some(0.5),
                ..Default::default()
            };
            let off = RenderSettings {
                skipping: false,
                ..on
            };
            let (a, b) = (
                render_rgba(&v, &cam, &on, &look).unwrap(),
                render_rgba(&v, &cam, &off, &look).unwrap(),
            );
            assert!(a.rgba.iter().any(|&x| x > 0.0));
            assert_eq!(a.rgba, b.rgba);
            assert_eq!(
                a.depth.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                b.depth.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
            );
        }
    }
}

#[test]
fn colour_renders_do_not_depend_on_thread_count() {
    // u8, so that the deep-row kernels run too; a transfer function clear below 40, so that
    // transparent chunks are passed over; bands of tiles are taken heaviest first, in an order
    // that depends on the timing, which must not show in the picture.
    let (blob, d) = blob();
    let data: Vec<u8> = blob.iter().map(|&x| (x * 230.0) as u8).collect();
    let v = AnyVolume::U8(Volume::new(
        Grid::new(&data, d).unwrap(),
        Geometry::default(),
    ));
    let tf = TransferFunction::from_points(&[
        (0.0, [0.0; 4]),
        (40.0, [0.0; 4]),
        (90.0, [1.0, 0.6, 0.2, 0.4]),
        (255.0, [1.0, 1.0, 1.0, 0.9]),
    ])
    .unwrap();
    let looks = [
        Look::Dvr(Dvr::new(tf.clone(), 1.0)),
        Look::Dvr(Dvr {
            lighting: Some(Lighting::default()),
            ..Dvr::new(tf, 1.0)
        }),
        Look::Iso {
            level: 120.0,
            color: [0.9, 0.8, 0.7],
            lighting: Lighting::default(),
        },
    ];
    let cam = Camera::orbit(31.0, 17.0, 150, 130);
    for look in &looks {
        for skipping in [true, false] {
            let images: Vec<_> = [1, 2, 3]
                .iter()
                .map(|&t| {
                    let s = RenderSettings {
                        exec: Exec::threads(t),
                        step: Some(0.5),
                        skipping,
                        jitter_seed: Some(5),
                        ..Default::default()
                    };
                    render_rgba(&v, &cam, &s, look).unwrap()
                })
                .collect();
            assert!(
                images[0].rgba.iter().any(|&x| x > 0.2),
                "the picture is empty"
            );
            for other in &images[1..] {
                let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&images[0].rgba), bits(&other.rgba));
                assert_eq!(bits(&images[0].depth), bits(&other.depth));
            }
        }
    }
}
