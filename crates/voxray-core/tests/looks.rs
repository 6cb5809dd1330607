//! Clipping, lighting, 2D and gradient-modulated transfer functions, pre-integration and the
//! hybrid image-geometry compositing, against analytic answers.

use glam::DVec3;
use voxray_core::{
    draw_box, render, render_rgba, render_with_mesh, AnyVolume, BoxStyle, Camera, Classify,
    ClipPlane, Clipping, Curve, Dvr, Geometry, Grid, Lighting, Look, MeshImage, Mode, Region2D,
    RenderSettings, TransferFunction, TransferFunction2D, Volume,
};

/// A ball of value 1 and radius `r` voxels centred in an `n`-cube, as signed distance
/// `r - |p - c|` clamped into [0, 1] over one voxel, so the level 0.5 lies at radius r - 0.5.
fn ball(n: usize, r: f64) -> Vec<f32> {
    let c = (n as f64 - 1.0) / 2.0;
    let mut data = Vec::with_capacity(n * n * n);
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let d = (DVec3::new(i as f64, j as f64, k as f64) - DVec3::splat(c)).length();
                data.push((r - d).clamp(0.0, 1.0) as f32);
            }
        }
    }
    data
}

fn plane(point: [f64; 3], normal: [f64; 3]) -> Clipping {
    let mut c = Clipping::default();
    c.planes[0] = Some(ClipPlane { point, normal });
    c
}

#[test]
fn a_clip_plane_through_the_centre_removes_half_the_ball_in_every_mode() {
    let (n, r) = (48usize, 18.0);
    let data = ball(n, r);
    let v = AnyVolume::F32(Volume::new(
        Grid::new(&data, [n; 3]).unwrap(),
        Geometry::default(),
    ));
    let c = (n as f64 - 1.0) / 2.0;
    let mut cam = Camera::orbit(0.0, 0.0, 96, 96);
    cam.view_width = Some(48.0); // half a voxel per pixel
    let clipped = RenderSettings {
        clipping: plane([c, c, c], [1.0, 0.0, 0.0]),
        step: Some(0.25),
        ..Default::default()
    };
    // The half disk of the level-0.5 radius, in pixels.
    let rr = r - 0.5;
    let want = std::f64::consts::PI * rr * rr / 2.0 / 0.25;
    for mode in [Mode::Mip, Mode::Xray, Mode::Average, Mode::Minip] {
        let img = render(&v, &cam, &RenderSettings { mode, ..clipped }).unwrap();
        let rc = img.camera;
        let mut count = 0;
        for row in 0..96 {
            for col in 0..96 {
                let val = img.values[row * 96 + col];
                let inside = if mode == Mode::Minip {
                    // MinIP of the ball is 0 off the centre line; count rays that hit.
                    img.hit[row * 96 + col]
                } else {
                    val >= 0.5 * if mode == Mode::Mip { 1.0 } else { 0.0 } && val > 0.0
                };
                let x = rc.ray(row as f64, col as f64).origin.x;
                if inside && mode != Mode::Minip {
                    assert!(x >= c - 0.5, "{mode:?}: a pixel left of the plane at x {x}");
                }
                if mode == Mode::Mip && val >= 0.5 {
                    count += 1;
                }
                if mode == Mode::Minip && inside {
                    assert!(x >= c - 0.5, "minip hit left of the plane");
                }
            }
        }
        if mode == Mode::Mip {
            let err = (count as f64 - want).abs() / want;
            assert!(err < 0.01, "{count} pixels vs {want:.0}");
        }
    }
    // Facing the camera, the plane halves every chord: the line integral through the centre
    // is the radius (the ramp of the clamped distance is symmetric about r - 0.5).
    let facing = RenderSettings {
        mode: Mode::Xray,
        clipping: plane([c, c, c], [0.0, 0.0, 1.0]),
        step: Some(0.1),
        ..Default::default()
    };
    let img = render(&v, &cam, &facing).unwrap();
    let full = render(
        &v,
        &cam,
        &RenderSettings {
            clipping: Clipping::default(),
            ..facing
        },
    )
    .unwrap();
    let centre = 48 * 96 + 48;
    assert!(
        (img.values[centre] as f64 - rr).abs() < 0.05,
        "{} vs {rr}",
        img.values[centre]
    );
    assert!((full.values[centre] as f64 - 2.0 * rr).abs() < 0.1);
    // In colour too: DVR and iso keep only the +x half.
    let tf =
        TransferFunction::from_points(&[(0.0, [1.0, 1.0, 1.0, 0.0]), (1.0, [1.0; 4])]).unwrap();
    for look in [
        Look::Dvr(Dvr::new(tf, 1.0)),
        Look::Iso {
            level: 0.5,
            color: [1.0; 3],
            lighting: Lighting::default(),
        },
    ] {
        let img = render_rgba(&v, &cam, &clipped, &look).unwrap();
        let whole = RenderSettings {
            clipping: Clipping::default(),
            ..clipped
        };
        let all = render_rgba(&v, &cam, &whole, &look).unwrap();
        let (mut count, mut total) = (0, 0);
        for p in 0..96 * 96 {
            if all.rgba[p * 4 + 3] > 0.5 {
                total += 1;
            }
            if img.rgba[p * 4 + 3] > 0.5 {
                count += 1;
                let x = img.camera.ray((p / 96) as f64, (p % 96) as f64).origin.x;
                assert!(x >= c - 0.5);
            }
        }
        let half = total as f64 / 2.0;
        assert!(
            (count as f64 - half).abs() / half < 0.01,
            "{count} vs {half}"
        );
        if matches!(look, Look::Iso { .. }) {
            assert!(
                (count as f64 - want).abs() / want < 0.01,
                "{count} vs {want:.0}"
            );
        }
    }
}

#[test]
fn a_crop_box_cuts_chords_to_its_extent() {
    let d = [20usize, 16, 12];
    let data = vec![1.0f32; d[0] * d[1] * d[2]];
    let g = Geometry::new(
        [0.5, 1.0, 2.0],
        [1.0, 2.0, 3.0],
        Geometry::default().direction,
    )
    .unwrap();
    let v = AnyVolume::F32(Volume::new(Grid::new(&data, d).unwrap(), g));
    // World z spans 3 - 1 .. 3 + 11 * 2 + 1 = 2 .. 26; crop to 7.5 .. 19.
    let mut clipping = Clipping {
        crop: Some([[-100.0, -100.0, 7.5], [100.0, 100.0, 19.0]]),
        ..Default::default()
    };
    let s = RenderSettings {
        mode: Mode::Xray,
        clipping,
        step: Some(0.3),
        ..Default::default()
    };
    let img = render(&v, &Camera::orbit(0.0, 0.0, 8, 8), &s).unwrap();
    assert!(img.hit.iter().filter(|&&h| h).count() > 20);
    for (p, &x) in img.values.iter().enumerate() {
        assert!(!img.hit[p] || (x - 11.5).abs() < 1e-4, "{x}");
    }
    // Crop in x to the middle: only the columns over world x 4 .. 8 hit.
    clipping.crop = Some([[4.0, -100.0, -100.0], [8.0, 100.0, 100.0]]);
    let img = render(
        &v,
        &Camera::orbit(0.0, 0.0, 40, 40),
        &RenderSettings { clipping, ..s },
    )
    .unwrap();
    for (p, &hit) in img.hit.iter().enumerate() {
        let x = img.camera.ray((p / 40) as f64, (p % 40) as f64).origin.x;
        if (x - 6.0).abs() < 1.9 && img.values[p] > 0.0 {
            assert!(hit);
        }
        if hit {
            assert!((4.0..=8.0).contains(&x), "hit at x {x}");
        }
    }
}

/// Values along z: 0 up to z = 10, a ramp of slope 0.1 per voxel to z = 30, then 2.
fn ramp_volume() -> (Vec<f32>, [usize; 3]) {
    let d = [8usize, 8, 40];
    let mut data = Vec::new();
    for k in 0..d[2] {
        let v = ((k as f32 - 10.0) * 0.1).clamp(0.0, 2.0);
        data.extend(vec![v; d[0] * d[1]]);
    }
    (data, d)
}

fn centre_alpha(v: &AnyVolume<'_>, look: &Look) -> f32 {
    let s = RenderSettings {
        step: Some(0.25),
        ..Default::default()
    };
    let img = render_rgba(v, &Camera::orbit(0.0, 0.0, 8, 8), &s, look).unwrap();
    img.rgba[(4 * 8 + 4) * 4 + 3]
}

#[test]
fn gradient_opacity_and_2d_functions_keep_only_the_ramp() {
    let (data, d) = ramp_volume();
    let v = AnyVolume::F32(Volume::new(
        Grid::new(&data, d).unwrap(),
        Geometry::default(),
    ));
    let a = 0.05f32;
    // Opaque only where the gradient is near 0.1 per unit: the 20 voxels of the ramp.
    let beer = |len: f32| 1.0 - (1.0 - a).powf(len);
    let flat =
        TransferFunction::from_points(&[(-1.0, [1.0, 1.0, 1.0, a]), (3.0, [1.0, 1.0, 1.0, a])])
            .unwrap();
    let everywhere = centre_alpha(
        &v,
        &Look::Dvr(Dvr {
            early_stop: 1.0,
            ..Dvr::new(flat.clone(), 1.0)
        }),
    );
    assert!((everywhere - beer(40.0)).abs() < 1e-4);
    let modulated = Look::Dvr(Dvr {
        gradient_opacity: Some(
            Curve::from_points(&[(0.07, 0.0), (0.071, 1.0), (0.2, 1.0), (0.201, 0.0)]).unwrap(),
        ),
        early_stop: 1.0,
        ..Dvr::new(flat, 1.0)
    });
    let two_d = Look::Dvr(Dvr {
        classify: Classify::ValueGradient(
            TransferFunction2D::from_regions(&[Region2D {
                value: [-1.0, 3.0],
                gradient: [0.07, 0.2],
                rgba: [1.0, 1.0, 1.0, a],
            }])
            .unwrap(),
        ),
        early_stop: 1.0,
        ..Dvr::new(
            TransferFunction::from_points(&[(0.0, [0.0; 4])]).unwrap(),
            1.0,
        )
    });
    for look in [modulated, two_d] {
        let got = centre_alpha(&v, &look);
        // The central difference blurs each kink over half a voxel on either side.
        assert!(
            got > beer(19.0) && got < beer(21.0),
            "{got} vs {}",
            beer(20.0)
        );
        // Skipping on and off agree.
        let s = RenderSettings {
            step: Some(0.25),
            ..Default::default()
        };
        let cam = Camera::orbit(20.0, 10.0, 12, 12);
        let on = render_rgba(&v, &cam, &s, &look).unwrap();
        let off = render_rgba(
            &v,
            &cam,
            &RenderSettings {
                skipping: false,
                ..s
            },
            &look,
        )
        .unwrap();
        assert_eq!(on.rgba, off.rgba);
    }
}

#[test]
fn a_light_sixty_degrees_off_gives_the_blinn_phong_value_at_the_ball_centre() {
    let (n, r) = (40usize, 15.0);
    let data = ball(n, r);
    let v = AnyVolume::F32(Volume::new(
        Grid::new(&data, [n; 3]).unwrap(),
        Geometry::default(),
    ));
    let t = 60f64.to_radians();
    // The camera looks along +z: toward the viewer is -z. The light is 60 degrees off it.
    let lighting = Lighting {
        direction: Some([t.sin(), 0.0, -t.cos()]),
        ..Default::default()
    };
    let look = Look::Iso {
        level: 0.5,
        color: [1.0, 1.0, 1.0],
        lighting,
    };
    let img = render_rgba(
        &v,
        &Camera::orbit(0.0, 0.0, 9, 9),
        &RenderSettings {
            step: Some(0.25),
            ..Default::default()
        },
        &look,
    )
    .unwrap();
    let got = img.rgba[(4 * 9 + 4) * 4];
    let half = (t / 2.0).cos() as f32;
    let want = 0.2 + 0.7 * 0.5 + 0.3 * half.powf(40.0);
    assert!((got - want).abs() < 0.01, "{got} vs {want}");
}

/// A sharp transfer function (a band 2 values wide) over a field that changes by ~0.9 values
/// per sample: the slab artifacts pre-integration removes.
#[test]
fn preintegration_is_closer_to_the_fine_reference_and_skips_exactly() {
    let d = [24usize, 24, 24];
    let mut data = Vec::new();
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                data.push(
                    (i as f32 * 1.7 + j as f32 * 2.3 + k as f32 * 1.1 + ((i * j) % 7) as f32) * 1.3,
                );
            }
        }
    }
    let v = AnyVolume::F32(Volume::new(
        Grid::new(&data, d).unwrap(),
        Geometry::default(),
    ));
    let tf = TransferFunction::from_points(&[
        (0.0, [0.0; 4]),
        (49.0, [0.0; 4]),
        (50.0, [1.0, 0.7, 0.3, 0.8]),
        (51.0, [1.0, 0.7, 0.3, 0.8]),
        (52.0, [0.0; 4]),
        (150.0, [0.0; 4]),
    ])
    .unwrap();
    let cam = Camera::orbit(30.0, 20.0, 48, 48);
    let render_at = |step: f64, pre: bool, skipping: bool| {
        let look = Look::Dvr(Dvr {
            preintegrated: pre,
            early_stop: 1.0,
            ..Dvr::new(tf.clone(), 1.0)
        });
        let s = RenderSettings {
            step: Some(step),
            skipping,
            ..Default::default()
        };
        render_rgba(&v, &cam, &s, &look).unwrap().rgba
    };
    let reference = render_at(0.01, false, false);
    let rms = |a: &[f32]| {
        (a.iter()
            .zip(&reference)
            .map(|(x, y)| ((x - y) as f64).powi(2))
            .sum::<f64>()
            / a.len() as f64)
            .sqrt()
    };
    let plain = rms(&render_at(0.5, false, true));
    let pre = rms(&render_at(0.5, true, true));
    assert!(pre < 0.75 * plain, "pre-integrated {pre} vs plain {plain}");
    let (on, off) = (render_at(0.5, true, true), render_at(0.5, true, false));
    let worst = on
        .iter()
        .zip(&off)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(worst < 1e-5, "{worst}");
}

#[test]
fn a_surface_inside_a_uniform_fog_shows_through_by_beer_lambert() {
    let d = [10usize, 10, 20];
    let data = vec![1.0f32; 10 * 10 * 20];
    let v = AnyVolume::F32(Volume::new(
        Grid::new(&data, d).unwrap(),
        Geometry::default(),
    ));
    let a = 0.05f32;
    let tf = TransferFunction::from_points(&[(0.0, [0.2, 0.4, 1.0, a]), (2.0, [0.2, 0.4, 1.0, a])])
        .unwrap();
    let look = Look::Dvr(Dvr {
        early_stop: 1.0,
        ..Dvr::new(tf, 1.0)
    });
    let cam = Camera::orbit(0.0, 0.0, 6, 6);
    let s = RenderSettings {
        step: Some(0.2),
        ..Default::default()
    };
    let plain = render_rgba(&v, &cam, &s, &look).unwrap();
    // A red surface 7.3 units behind the box's front face (z = -0.5).
    let rc = plain.camera;
    let entry = (DVec3::new(4.5, 4.5, -0.5) - rc.eye).dot(rc.forward);
    let t_mesh = (entry + 7.3) as f32;
    let mesh = MeshImage {
        rgba: [1.0, 0.0, 0.0, 1.0].repeat(36),
        depth: vec![t_mesh; 36],
    };
    let img = render_with_mesh(&v, &cam, &s, &look, &mesh).unwrap();
    let through = (1.0 - a).powf(7.3);
    let p = (3 * 6 + 3) * 4;
    assert!(
        (img.rgba[p] - ((1.0 - through) * 0.2 + through)).abs() < 1e-4,
        "{}",
        img.rgba[p]
    );
    assert!((img.rgba[p + 2] - (1.0 - through)).abs() < 1e-4);
    assert!((img.rgba[p + 3] - 1.0).abs() < 1e-6);
}

#[test]
fn the_box_overlay_hides_back_edges_behind_opaque_volume() {
    let d = [16usize, 16, 16];
    let data = vec![1.0f32; 16 * 16 * 16];
    let g = Geometry::default();
    let v = AnyVolume::F32(Volume::new(Grid::new(&data, d).unwrap(), g));
    let cam = Camera::orbit(30.0, -25.0, 80, 80);
    let opaque = TransferFunction::from_points(&[(0.0, [0.5, 0.5, 0.5, 1.0])]).unwrap();
    let clear = TransferFunction::from_points(&[(0.0, [0.0; 4])]).unwrap();
    let corners = g.box_corners(d);
    let style = BoxStyle::default();
    let mut seen = Vec::new();
    for tf in [clear, opaque] {
        let mut img = render_rgba(
            &v,
            &cam,
            &RenderSettings::default(),
            &Look::Dvr(Dvr::new(tf, 1.0)),
        )
        .unwrap();
        draw_box(&mut img, &corners, &style).unwrap();
        seen.push(img);
    }
    // The corner farthest from the eye: edges meeting there are behind the volume.
    let rc = seen[0].camera;
    let far = (0..8)
        .max_by(|&a, &b| {
            let t = |c: usize| (corners[c] - rc.eye).dot(rc.forward);
            t(a).total_cmp(&t(b))
        })
        .unwrap();
    let near = 7 - far;
    let mid_pixel = |a: usize, b: usize| {
        let m = 0.5 * (corners[a] + corners[b]) - rc.eye;
        let col = m.dot(rc.right) / rc.pixel + 40.0 - 0.5;
        let row = 40.0 - 0.5 - m.dot(rc.up) / rc.pixel;
        (row.round() as usize * 80 + col.round() as usize) * 4
    };
    let is_line = |img: &voxray_core::RgbaImage, p: usize| {
        img.rgba[p + 3] == 1.0 && (img.rgba[p] - 0.5).abs() > 0.05
    };
    for bit in [1usize, 2, 4] {
        let back = mid_pixel(far, far ^ bit);
        assert!(
            is_line(&seen[0], back),
            "a back edge shows through clear volume"
        );
        assert!(
            !is_line(&seen[1], back),
            "a back edge hidden by opaque volume"
        );
        let front = mid_pixel(near, near ^ bit);
        assert!(
            is_line(&seen[0], front) && is_line(&seen[1], front),
            "front edges always show"
        );
    }
}
