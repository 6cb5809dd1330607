//! Projection renders against known answers, and the invariants of the tile and brick design.

use voxray_core::{
    render, render_brick, AnyVolume, Brick, Camera, Exec, Geometry, GlobalGrid, Grid,
    Interpolation, Mode, Orientation, Projection, RenderSettings, Volume,
};

fn blob(d: [usize; 3]) -> Vec<f32> {
    let mut out = Vec::new();
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                let (x, y, z) = (i as f32 - 9.0, j as f32 - 7.0, k as f32 - 11.0);
                let g = (-(x * x + y * y + z * z) / 30.0).exp();
                let ripple = ((i * 31 + j * 17 + k * 7) % 13) as f32 * 0.01;
                out.push(g + ripple);
            }
        }
    }
    out
}

/// Depths as bits, so that NaN (a miss) compares equal to NaN.
fn depth_bits(image: &voxray_core::Image) -> Option<Vec<u32>> {
    image
        .depth
        .as_ref()
        .map(|d| d.iter().map(|x| x.to_bits()).collect())
}

fn settings(mode: Mode) -> RenderSettings {
    RenderSettings {
        mode,
        depth: matches!(mode, Mode::Mip | Mode::Minip),
        ..Default::default()
    }
}

#[test]
fn constant_box_along_each_axis_is_constant_and_exact() {
    let d = [12usize, 10, 7];
    let data = vec![2.5f32; d[0] * d[1] * d[2]];
    let spacing = [0.7, 1.3, 2.0];
    let g = Geometry::new(spacing, [0.0; 3], Geometry::default().direction).unwrap();
    let v = AnyVolume::F32(Volume::new(Grid::new(&data, d).unwrap(), g));
    // Looking along z, x and y: orbit (0, 0), azimuth 90, elevation -90.
    for (az, el, axis) in [(0.0, 0.0, 2), (90.0, 0.0, 0), (0.0, -90.0, 1)] {
        let mut cam = Camera::orbit(az, el, 64, 48);
        cam.zoom = 0.8;
        for interp in [Interpolation::Nearest, Interpolation::Trilinear] {
            let s = RenderSettings {
                mode: Mode::Xray,
                interpolation: interp,
                ..Default::default()
            };
            let img = render(&v, &cam, &s).unwrap();
            let want = 2.5 * d[axis] as f32 * spacing[axis] as f32;
            let inside: Vec<f32> = img
                .values
                .iter()
                .zip(&img.hit)
                .filter(|(_, &h)| h)
                .map(|(&v, _)| v)
                .collect();
            assert!(inside.len() > 500, "silhouette too small: {}", inside.len());
            for &x in &inside {
                assert!(
                    ((x - want) / want).abs() < 1e-6,
                    "axis {axis}: {x} vs {want}"
                );
            }
            assert!(img.values.iter().all(|x| x.is_finite()));
            let avg = render(
                &v,
                &cam,
                &RenderSettings {
                    mode: Mode::Average,
                    ..s
                },
            )
            .unwrap();
            for (&x, &h) in avg.values.iter().zip(&avg.hit) {
                assert!(!h || (x - 2.5).abs() < 1e-5, "average {x}");
            }
        }
    }
}

#[test]
fn images_do_not_depend_on_thread_count() {
    let d = [19, 15, 23];
    let data = blob(d);
    let v = AnyVolume::F32(Volume::new(
        Grid::new(&data, d).unwrap(),
        Geometry::default(),
    ));
    let cam = Camera::orbit(33.0, -21.0, 45, 37);
    for mode in [Mode::Xray, Mode::Mip, Mode::Minip, Mode::Average] {
        let images: Vec<_> = [1, 2, 4]
            .iter()
            .map(|&t| {
                let s = RenderSettings {
                    exec: Exec::threads(t),
                    jitter_seed: Some(7),
                    ..settings(mode)
                };
                render(&v, &cam, &s).unwrap()
            })
            .collect();
        assert_eq!(images[0].values, images[1].values);
        assert_eq!(images[0].values, images[2].values);
        assert_eq!(depth_bits(&images[0]), depth_bits(&images[2]));
    }
}

#[test]
fn skipping_leaves_the_image_unchanged() {
    // Mostly empty: a blob in a zero box, so bricks are skipped.
    let d = [40, 33, 37];
    let mut data = vec![0u16; d[0] * d[1] * d[2]];
    for k in 8..30 {
        for j in 5..20 {
            for i in 12..31 {
                data[(k * d[1] + j) * d[0] + i] = ((i * 7 + j * 13 + k * 3) % 1000) as u16;
            }
        }
    }
    let v = AnyVolume::U16(Volume::new(
        Grid::new(&data, d).unwrap(),
        Geometry::default(),
    ));
    for (az, el) in [(0.0, 0.0), (27.0, 41.0), (90.0, 0.0), (200.0, -63.0)] {
        let cam = Camera::orbit(az, el, 50, 40);
        for mode in [Mode::Xray, Mode::Mip, Mode::Minip, Mode::Average] {
            for interp in [Interpolation::Nearest, Interpolation::Trilinear] {
                let on = RenderSettings {
                    interpolation: interp,
                    ..settings(mode)
                };
                let off = RenderSettings {
                    skipping: false,
                    ..on
                };
                let (a, b) = (
                    render(&v, &cam, &on).unwrap(),
                    render(&v, &cam, &off).unwrap(),
                );
                assert_eq!(a.values, b.values, "{mode:?} {az} {el}");
                assert_eq!(depth_bits(&a), depth_bits(&b), "depth {mode:?} {az} {el}");
            }
        }
    }
}

#[test]
fn skipping_is_exact_across_many_coarse_bricks() {
    // Large enough for several coarse bricks per axis, with empty and busy regions.
    let d = [100usize, 90, 70];
    let mut data = vec![0u8; d[0] * d[1] * d[2]];
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                let busy = (i / 13 + j / 11 + k / 9) % 3 == 0;
                if busy {
                    data[(k * d[1] + j) * d[0] + i] = ((i * 7 + j * 3 + k * 5) % 200) as u8 + 1;
                }
            }
        }
    }
    let v = AnyVolume::U8(Volume::new(
        Grid::new(&data, d).unwrap(),
        Geometry::default(),
    ));
    for (az, el) in [(0.0, 0.0), (30.0, 20.0), (-75.0, 48.0), (180.0, -89.0)] {
        let cam = Camera::orbit(az, el, 64, 56);
        for mode in [Mode::Xray, Mode::Mip, Mode::Minip, Mode::Average] {
            let on = settings(mode);
            let off = RenderSettings {
                skipping: false,
                ..on
            };
            let (a, b) = (
                render(&v, &cam, &on).unwrap(),
                render(&v, &cam, &off).unwrap(),
            );
            assert_eq!(a.values, b.values, "{mode:?} {az} {el}");
            assert_eq!(depth_bits(&a), depth_bits(&b), "depth {mode:?} {az} {el}");
        }
    }
}

#[test]
fn skipping_keeps_the_first_of_tied_maxima() {
    // Few distinct values with plateaus at the top: ties everywhere, as in 8-bit CT.
    let d = [37usize, 29, 33];
    let mut data = vec![0u8; d[0] * d[1] * d[2]];
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                let r2 = (i as i32 - 18).pow(2) + (j as i32 - 14).pow(2) + (k as i32 - 16).pow(2);
                let v = if r2 < 100 {
                    255
                } else {
                    ((i / 5 + j / 7 + k / 3) % 4) as u8 * 60
                };
                data[(k * d[1] + j) * d[0] + i] = v;
            }
        }
    }
    let v = AnyVolume::U8(Volume::new(
        Grid::new(&data, d).unwrap(),
        Geometry::default(),
    ));
    for (az, el) in [(0.0, 0.0), (33.0, 21.0), (-120.0, 64.0)] {
        let cam = Camera::orbit(az, el, 48, 44);
        for mode in [Mode::Mip, Mode::Minip] {
            for interp in [Interpolation::Nearest, Interpolation::Trilinear] {
                let on = RenderSettings {
                    interpolation: interp,
                    ..settings(mode)
                };
                let off = RenderSettings {
                    skipping: false,
                    ..on
                };
                let (a, b) = (
                    render(&v, &cam, &on).unwrap(),
                    render(&v, &cam, &off).unwrap(),
                );
                assert_eq!(a.values, b.values, "{mode:?} {interp:?} {az} {el}");
                assert_eq!(
                    depth_bits(&a),
                    depth_bits(&b),
                    "depth {mode:?} {interp:?} {az} {el}"
                );
            }
        }
    }
}

#[test]
fn two_bricks_make_the_whole_image() {
    let d = [19usize, 15, 23];
    let data = blob(d);
    let g = Geometry::new(
        [1.0, 0.8, 1.5],
        [3.0, -2.0, 1.0],
        Geometry::default().direction,
    )
    .unwrap();
    let global = GlobalGrid {
        dims: d,
        geometry: g,
    };
    let whole = AnyVolume::F32(Volume::new(Grid::new(&data, d).unwrap(), g));
    // Split along z at 9: brick A owns z in [0, 9) with one ghost slice, brick B [9, 23).
    let slab = |k0: usize, k1: usize| data[k0 * d[0] * d[1]..k1 * d[0] * d[1]].to_vec();
    let (da, db) = (slab(0, 10), slab(8, 23));
    let a = Brick {
        grid: Grid::new(&da, [d[0], d[1], 10]).unwrap(),
        offset: [0, 0, 0],
        lo: [0; 3],
        hi: [d[0], d[1], 9],
    };
    let b = Brick {
        grid: Grid::new(&db, [d[0], d[1], 15]).unwrap(),
        offset: [0, 0, 8],
        lo: [0, 0, 9],
        hi: d,
    };
    for cam in [
        Camera::orbit(10.0, 75.0, 31, 29),
        Camera::orbit(-60.0, 20.0, 31, 29),
    ] {
        for mode in [Mode::Mip, Mode::Minip, Mode::Xray] {
            let s = settings(mode);
            let full = render(&whole, &cam, &s).unwrap();
            let mut pa = render_brick(&a, &global, &cam, &s).unwrap();
            let pb = render_brick(&b, &global, &cam, &s).unwrap();
            pa.combine(&pb).unwrap();
            let joined = pa.finish(0.0);
            if mode == Mode::Xray {
                for (x, y) in joined.values.iter().zip(&full.values) {
                    assert!((x - y).abs() <= 1e-5 * y.abs().max(1.0), "{x} vs {y}");
                }
            } else {
                assert_eq!(joined.values, full.values, "{mode:?}");
                assert_eq!(depth_bits(&joined), depth_bits(&full), "{mode:?}");
            }
        }
    }
}

#[test]
fn brick_without_ghost_is_refused() {
    let d = [8usize, 8, 8];
    let data = vec![0u8; 8 * 8 * 4];
    let global = GlobalGrid {
        dims: d,
        geometry: Geometry::default(),
    };
    let b = Brick {
        grid: Grid::new(&data, [8, 8, 4]).unwrap(),
        offset: [0, 0, 4],
        lo: [0, 0, 4],
        hi: d,
    };
    let e = render_brick(
        &b,
        &global,
        &Camera::orbit(0.0, 0.0, 4, 4),
        &settings(Mode::Mip),
    )
    .unwrap_err();
    assert!(e.to_string().contains("ghost"), "{e}");
}

#[test]
fn perspective_rays_from_inside_the_box_are_clipped_at_the_eye() {
    let d = [16usize; 3];
    let data = vec![1.0f32; 16 * 16 * 16];
    let v = AnyVolume::F32(Volume::new(
        Grid::new(&data, d).unwrap(),
        Geometry::default(),
    ));
    let cam = Camera {
        projection: Projection::Perspective { fov_deg: 10.0 },
        orientation: Orientation::LookAt {
            eye: [7.5, 7.5, 7.5],
            target: [7.5, 7.5, 20.0],
            up: [0.0, -1.0, 0.0],
        },
        ..Camera::orbit(0.0, 0.0, 9, 9)
    };
    let img = render(&v, &cam, &settings(Mode::Xray)).unwrap();
    // The central ray runs from the eye at z = 7.5 to the face at z = 15.5.
    assert!(
        (img.values[4 * 9 + 4] - 8.0).abs() < 1e-4,
        "{}",
        img.values[40]
    );
}

#[test]
fn bad_settings_are_named() {
    let data = vec![0u8; 8];
    let v = AnyVolume::U8(Volume::new(
        Grid::new(&data, [2, 2, 2]).unwrap(),
        Geometry::default(),
    ));
    let cam = Camera::orbit(0.0, 0.0, 4, 4);
    for (s, name) in [
        (
            RenderSettings {
                step: Some(0.0),
                ..Default::default()
            },
            "`step`",
        ),
        (
            RenderSettings {
                step: Some(f64::NAN),
                ..Default::default()
            },
            "`step`",
        ),
        (
            RenderSettings {
                step: Some(1e-9),
                ..Default::default()
            },
            "`step`",
        ),
        (
            RenderSettings {
                exec: Exec {
                    threads: Some(0),
                    ..Default::default()
                },
                ..Default::default()
            },
            "`threads`",
        ),
        (
            RenderSettings {
                mode: Mode::Xray,
                depth: true,
                ..Default::default()
            },
            "`depth`",
        ),
    ] {
        let e = render(&v, &cam, &s).unwrap_err().to_string();
        assert!(e.contains(name), "{e}");
    }
    assert!(Mode::parse("mpi")
        .unwrap_err()
        .to_string()
        .contains("xray, mip, minip, average"));
}

/// A small deterministic generator for the randomized scenes below.
struct Lcg(u64);

impl Lcg {
    fn unit(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

/// MIP and MinIP under parallel rays go brick by brick in order of the bricks' bounds; the
/// answer, depth included, must be the plain loop's for any scene: rotated and anisotropic
/// grids, axis-aligned views (rays parallel to faces), clip planes, jitter, NaN, plateaus of
/// tied values and bricks of a larger volume with their own offsets.
#[test]
fn brick_order_extremes_equal_the_plain_loop_on_random_scenes() {
    use voxray_core::{ClipPlane, Clipping};
    let mut rng = Lcg(0x5eed);
    for scene in 0..24 {
        let d = [
            rng.range(9.0, 40.0) as usize,
            rng.range(2.0, 30.0) as usize,
            rng.range(5.0, 35.0) as usize,
        ];
        let n = d[0] * d[1] * d[2];
        // Smooth hills plus plateaus: the top values tie often.
        let centre = [0, 1, 2].map(|a| rng.range(0.0, d[a] as f64));
        let values: Vec<f32> = (0..n)
            .map(|p| {
                let (i, j, k) = (p % d[0], (p / d[0]) % d[1], p / (d[0] * d[1]));
                let r2 = (i as f64 - centre[0]).powi(2)
                    + (j as f64 - centre[1]).powi(2)
                    + (k as f64 - centre[2]).powi(2);
                let hill = 200.0 * (-r2 / 40.0).exp();
                let v = if rng.unit() < 0.05 {
                    0.0
                } else {
                    hill + 20.0 * rng.unit()
                };
                (v.min(150.0) as f32).floor()
            })
            .collect();
        let c = [(0.5f64).cos(), (0.5f64).sin()];
        let geometry = Geometry {
            spacing: [
                rng.range(0.5, 2.0),
                rng.range(0.5, 2.0),
                rng.range(0.5, 2.0),
            ],
            origin: [rng.range(-5.0, 5.0), 0.0, 3.0],
            direction: if scene % 3 == 0 {
                [[c[0], c[1], 0.0], [-c[1], c[0], 0.0], [0.0, 0.0, 1.0]]
            } else {
                Geometry::default().direction
            },
        };
        let views: [(f64, f64); 3] = if scene % 4 == 0 {
            [(0.0, 0.0), (90.0, 0.0), (0.0, 90.0)]
        } else {
            [
                (rng.range(-180.0, 180.0), rng.range(-89.0, 89.0)),
                (rng.range(-180.0, 180.0), rng.range(-89.0, 89.0)),
                (rng.range(-180.0, 180.0), rng.range(-89.0, 89.0)),
            ]
        };
        let mut clipping = Clipping::default();
        if scene % 5 == 1 {
            let box_ = geometry.box_corners(d);
            let mid = [0, 1, 2].map(|a| box_.iter().map(|p| p[a]).sum::<f64>() / 8.0);
            clipping.planes[0] = Some(ClipPlane {
                point: mid,
                normal: [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), 0.3],
            });
        }
        let u8s: Vec<u8> = values.iter().map(|&v| v as u8).collect();
        let i16s: Vec<i16> = values.iter().map(|&v| v as i16 - 60).collect();
        let mut f32s = values.clone();
        if scene % 6 == 2 {
            f32s[n / 2] = f32::NAN;
        }
        let volumes = [
            AnyVolume::U8(Volume::new(Grid::new(&u8s, d).unwrap(), geometry)),
            AnyVolume::I16(Volume::new(Grid::new(&i16s, d).unwrap(), geometry)),
            AnyVolume::F32(Volume::new(Grid::new(&f32s, d).unwrap(), geometry)),
        ];
        for (which, v) in volumes.iter().enumerate() {
            for &(az, el) in &views {
                let cam = Camera {
                    zoom: rng.range(0.7, 1.6),
                    ..Camera::orbit(az, el, 37, 29)
                };
                for mode in [Mode::Mip, Mode::Minip] {
                    for interp in [Interpolation::Trilinear, Interpolation::Nearest] {
                        let on = RenderSettings {
                            interpolation: interp,
                            jitter_seed: (scene % 2 == 1).then_some(scene as u64),
                            clipping,
                            ..settings(mode)
                        };
                        let off = RenderSettings {
                            skipping: false,
                            ..on
                        };
                        let (a, b) = (
                            render(v, &cam, &on).unwrap(),
                            render(v, &cam, &off).unwrap(),
                        );
                        let what =
                            format!("scene {scene} volume {which} {mode:?} {interp:?} {az} {el}");
                        let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                        assert_eq!(bits(&a.values), bits(&b.values), "{what}");
                        assert_eq!(depth_bits(&a), depth_bits(&b), "depth {what}");
                    }
                }
            }
        }
        // A brick of the volume (with its ghost layer) under the global camera.
        let global = GlobalGrid { dims: d, geometry };
        let lo = [d[0] / 3, 0, d[2] / 2];
        let hi = [d[0], d[1], d[2]];
        let offset = [lo[0] - 1, 0, lo[2] - 1];
        let size = [hi[0] - offset[0], d[1], hi[2] - offset[2]];
        let piece: Vec<u8> = (0..size[0] * size[1] * size[2])
            .map(|p| {
                let (i, j, k) = (
                    p % size[0],
                    (p / size[0]) % size[1],
                    p / (size[0] * size[1]),
                );
                u8s[((k + offset[2]) * d[1] + j + offset[1]) * d[0] + i + offset[0]]
            })
            .collect();
        let brick = Brick {
            grid: Grid::new(&piece, size).unwrap(),
            offset,
            lo,
            hi,
        };
        let cam = Camera::orbit(rng.range(-180.0, 180.0), rng.range(-80.0, 80.0), 31, 27);
        for mode in [Mode::Mip, Mode::Minip] {
            let on = settings(mode);
            let off = RenderSettings {
                skipping: false,
                ..on
            };
            let a = render_brick(&brick, &global, &cam, &on).unwrap();
            let b = render_brick(&brick, &global, &cam, &off).unwrap();
            assert_eq!(a.value, b.value, "brick scene {scene} {mode:?}");
            let bits = |x: &Option<Vec<f32>>| {
                x.as_ref()
                    .map(|d| d.iter().map(|v| v.to_bits()).collect::<Vec<_>>())
            };
            assert_eq!(
                bits(&a.depth),
                bits(&b.depth),
                "brick depth scene {scene} {mode:?}"
            );
        }
    }
}

/// Zoomed in far enough that a pixel is a small fraction of a voxel, around a corner where
/// eight bricks meet: every ray near the faces still finds the bricks that hold its samples.
#[test]
fn brick_order_extremes_hold_when_pixels_are_far_smaller_than_voxels() {
    let d = [24usize, 20, 19];
    let data: Vec<u8> = (0..d[0] * d[1] * d[2])
        .map(|p| ((p * 7919 + p / 23 * 31) % 251) as u8)
        .collect();
    let v = AnyVolume::U8(Volume::new(
        Grid::new(&data, d).unwrap(),
        Geometry::default(),
    ));
    for (az, el, width) in [(0.0, 0.0, 0.05), (33.0, 21.0, 0.01), (90.0, 45.0, 0.2)] {
        let cam = Camera {
            view_width: Some(width),
            target: Some([8.0, 8.0, 8.0]),
            ..Camera::orbit(az, el, 40, 40)
        };
        for mode in [Mode::Mip, Mode::Minip] {
            let on = settings(mode);
            let off = RenderSettings {
                skipping: false,
                ..on
            };
            let (a, b) = (
                render(&v, &cam, &on).unwrap(),
                render(&v, &cam, &off).unwrap(),
            );
            assert_eq!(a.values, b.values, "{mode:?} {az} {el} {width}");
            assert_eq!(
                depth_bits(&a),
                depth_bits(&b),
                "depth {mode:?} {az} {el} {width}"
            );
        }
    }
}
