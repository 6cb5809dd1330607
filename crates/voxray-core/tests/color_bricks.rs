//! Colour renders brick by brick, composited front to back, against the whole-volume render.

use glam::DVec3;
use voxray_core::{
    front_to_back, render_rgba, render_rgba_brick, AnyVolume, Brick, Camera, Dvr, Geometry,
    GlobalGrid, Grid, Lighting, Look, Projection, RenderSettings, TransferFunction, Volume,
    COLOR_GHOST,
};

fn field(d: [usize; 3]) -> Vec<f32> {
    let mut out = Vec::with_capacity(d[0] * d[1] * d[2]);
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                let p = DVec3::new(i as f64, j as f64, k as f64) - DVec3::new(10.0, 8.5, 7.0);
                let blob = (-(p.length_squared()) / 30.0).exp();
                out.push((blob + 0.15 * ((i * 7 + j * 3 + k * 5) % 11) as f64 / 11.0) as f32);
            }
        }
    }
    out
}

/// Cut `[0, n)` per axis into pieces of `size` (the last one shorter).
fn pieces(n: usize, size: usize) -> Vec<(usize, usize)> {
    (0..n.div_ceil(size))
        .map(|b| (b * size, ((b + 1) * size).min(n)))
        .collect()
}

fn bricked(
    data: &[f32],
    d: [usize; 3],
    g: Geometry,
    size: [usize; 3],
    cam: &Camera,
    s: &RenderSettings,
    look: &Look,
) -> Vec<f32> {
    let global = GlobalGrid {
        dims: d,
        geometry: g,
    };
    let mut owned = Vec::new();
    for (z0, z1) in pieces(d[2], size[2]) {
        for (y0, y1) in pieces(d[1], size[1]) {
            for (x0, x1) in pieces(d[0], size[0]) {
                owned.push(([x0, y0, z0], [x1, y1, z1]));
            }
        }
    }
    let mut parts = Vec::new();
    for &(lo, hi) in &owned {
        let off = lo.map(|v| v.saturating_sub(COLOR_GHOST));
        let end = [0, 1, 2].map(|a| (hi[a] + COLOR_GHOST).min(d[a]));
        let bd = [0, 1, 2].map(|a| end[a] - off[a]);
        let mut sub = Vec::with_capacity(bd[0] * bd[1] * bd[2]);
        for k in off[2]..end[2] {
            for j in off[1]..end[1] {
                sub.extend_from_slice(
                    &data[(k * d[1] + j) * d[0] + off[0]..(k * d[1] + j) * d[0] + end[0]],
                );
            }
        }
        let brick = Brick {
            grid: Grid::new(&sub, bd).unwrap(),
            offset: off,
            lo,
            hi,
        };
        parts.push(render_rgba_brick(&brick, &global, cam, s, look).unwrap());
    }
    let rc = parts[0].camera;
    let order = front_to_back(&owned, &global, &rc);
    let mut acc = parts[order[0]].clone();
    for &b in &order[1..] {
        acc.over(&parts[b]).unwrap();
    }
    acc.rgba
}

#[test]
fn bricks_composited_in_visibility_order_equal_the_whole_render() {
    let d = [21usize, 18, 15];
    let data = field(d);
    let g = Geometry::new(
        [1.0, 0.9, 1.2],
        [3.0, -2.0, 1.0],
        Geometry::default().direction,
    )
    .unwrap();
    let v = AnyVolume::F32(Volume::new(Grid::new(&data, d).unwrap(), g));
    let tf = TransferFunction::from_points(&[
        (0.1, [0.0; 4]),
        (0.4, [1.0, 0.6, 0.3, 0.3]),
        (1.0, [1.0, 1.0, 0.9, 0.7]),
    ])
    .unwrap();
    let looks = [
        Look::Dvr(Dvr {
            early_stop: 1.0,
            ..Dvr::new(tf.clone(), 1.0)
        }),
        Look::Dvr(Dvr {
            early_stop: 1.0,
            lighting: Some(Lighting::default()),
            ..Dvr::new(tf.clone(), 1.0)
        }),
        Look::Dvr(Dvr {
            early_stop: 1.0,
            preintegrated: true,
            ..Dvr::new(tf, 1.0)
        }),
        Look::Iso {
            level: 0.6,
            color: [1.0, 0.9, 0.8],
            lighting: Lighting::default(),
        },
    ];
    let mut persp = Camera::orbit(-35.0, 50.0, 30, 26);
    persp.projection = Projection::Perspective { fov_deg: 40.0 };
    let cams = [
        Camera::orbit(0.0, 0.0, 30, 26),
        Camera::orbit(33.0, -21.0, 30, 26),
        persp,
    ];
    let s = RenderSettings {
        step: Some(0.45),
        ..Default::default()
    };
    for look in &looks {
        for cam in &cams {
            let whole = render_rgba(&v, cam, &s, look).unwrap().rgba;
            assert!(whole.iter().any(|&x| x > 0.05));
            for size in [[8, 7, 6], [1, 18, 15], [21, 1, 4], [5, 5, 1]] {
                let got = bricked(&data, d, g, size, cam, &s, look);
                let worst = got
                    .iter()
                    .zip(&whole)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f32::max);
                assert!(worst < 1e-5, "{look:?} {size:?}: {worst}");
            }
        }
    }
}

#[test]
fn a_colour_brick_needs_two_ghost_voxels_and_a_step_of_at_most_one_voxel() {
    let d = [10usize, 10, 10];
    let data = vec![0.5f32; 1000];
    let global = GlobalGrid {
        dims: d,
        geometry: Geometry::default(),
    };
    let sub = &data[..10 * 10 * 6];
    // Owns z [0, 5) with one ghost slice only.
    let brick = Brick {
        grid: Grid::new(sub, [10, 10, 6]).unwrap(),
        offset: [0; 3],
        lo: [0; 3],
        hi: [10, 10, 5],
    };
    let tf = TransferFunction::from_points(&[(0.0, [1.0; 4])]).unwrap();
    let look = Look::Dvr(Dvr::new(tf, 1.0));
    let cam = Camera::orbit(0.0, 0.0, 8, 8);
    let e =
        render_rgba_brick(&brick, &global, &cam, &RenderSettings::default(), &look).unwrap_err();
    assert!(e.to_string().contains("2 ghost"), "{e}");
    let sub = &data[..10 * 10 * 7];
    let brick = Brick {
        grid: Grid::new(sub, [10, 10, 7]).unwrap(),
        ..brick
    };
    let s = RenderSettings {
        step: Some(1.5),
        ..Default::default()
    };
    let e = render_rgba_brick(&brick, &global, &cam, &s, &look).unwrap_err();
    assert!(e.to_string().contains("`step`"), "{e}");
}
