//! The mesh rasterizer: silhouettes against analytic discs, the z-buffer, and its alignment
//! with the volume ray caster.

use glam::DVec3;
use voxray_core::{
    isosurface, render, render_mesh, AnyVolume, Camera, Exec, Geometry, Grid, IsoSettings, Mode,
    Projection, RenderSettings, Shading, Volume,
};

fn sphere(d: usize, c: f64, r: f64) -> Vec<f32> {
    let mut out = Vec::new();
    for k in 0..d {
        for j in 0..d {
            for i in 0..d {
                out.push(
                    (r - (DVec3::new(i as f64, j as f64, k as f64) - DVec3::splat(c)).length())
                        as f32,
                );
            }
        }
    }
    out
}

#[test]
fn sphere_silhouette_is_the_projected_disc_and_matches_the_ray_caster() {
    let (d, c, r) = (48usize, 23.5, 16.0);
    let data = sphere(d, c, r);
    let g = Geometry::default();
    let grid = Grid::new(&data, [d; 3]).unwrap();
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
    for cam in [
        Camera::orbit(0.0, 0.0, 96, 96),
        Camera::orbit(37.0, -22.0, 96, 96),
    ] {
        let rc = cam.resolve(&g.box_corners([d; 3])).unwrap();
        let img = render_mesh(&mesh, &rc, &Shading::default(), &Exec::default()).unwrap();
        // Coverage against the analytic disc: every pixel farther than one pixel from the rim
        // is classified right.
        let mut wrong = 0;
        for row in 0..96 {
            for col in 0..96 {
                let ray = rc.ray(row as f64, col as f64);
                let w = DVec3::splat(c) - ray.origin;
                let dist = (w - ray.dir * w.dot(ray.dir)).length();
                let covered = img.rgba[(row * 96 + col) * 4 + 3] > 0.0;
                if (dist - r).abs() > rc.pixel && covered != (dist < r) {
                    wrong += 1;
                }
            }
        }
        assert_eq!(wrong, 0);
        // The ray caster's MIP above the level covers the same pixels to within the rim.
        let vol = AnyVolume::F32(Volume::new(grid, g));
        let mip = render(
            &vol,
            &cam,
            &RenderSettings {
                mode: Mode::Mip,
                depth: true,
                ..Default::default()
            },
        )
        .unwrap();
        for p in 0..96 * 96 {
            let (mesh_in, ray_in) = (img.rgba[p * 4 + 3] > 0.0, mip.values[p] > 0.0);
            if mesh_in && ray_in {
                // Surface depth is in front of (or at) the depth of the MIP's maximum.
                assert!(img.depth[p] <= mip.depth.as_ref().unwrap()[p] + 0.5);
            }
        }
    }
}

#[test]
fn nearer_surfaces_hide_farther_ones_and_threads_do_not_matter() {
    let (d, r) = (40usize, 7.0);
    // Two balls, one behind the other along the default view (+z).
    let mut data = vec![-1.0f32; d * d * d];
    for k in 0..d {
        for j in 0..d {
            for i in 0..d {
                let p = DVec3::new(i as f64, j as f64, k as f64);
                let a = r - (p - DVec3::new(19.5, 19.5, 10.0)).length();
                let b = r + 3.0 - (p - DVec3::new(19.5, 19.5, 29.0)).length();
                data[(k * d + j) * d + i] = a.max(b) as f32;
            }
        }
    }
    let g = Geometry::default();
    let grid = Grid::new(&data, [d; 3]).unwrap();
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
    let rc = Camera::orbit(0.0, 0.0, 64, 64)
        .resolve(&g.box_corners([d; 3]))
        .unwrap();
    let img = render_mesh(&mesh, &rc, &Shading::default(), &Exec::threads(1)).unwrap();
    // The centre pixel sees the near ball's front at z = 10 - 7 = 3 (eye plane at the box's
    // far side of the camera: depth is measured from it).
    let centre = 32 * 64 + 32;
    let front = rc.ray(32.0, 32.0);
    let hit = front.origin + front.dir * img.depth[centre] as f64;
    assert!((hit.z - 3.0).abs() < 0.1, "hit {hit:?}");
    let bits = |m: &voxray_core::MeshImage| {
        (
            m.rgba.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            m.depth.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        )
    };
    for t in [2, 4] {
        assert_eq!(
            bits(&img),
            bits(&render_mesh(&mesh, &rc, &Shading::default(), &Exec::threads(t)).unwrap())
        );
    }
    // Perspective works too and still puts the centre on the near ball.
    let cam = Camera {
        projection: Projection::Perspective { fov_deg: 30.0 },
        ..Camera::orbit(0.0, 0.0, 64, 64)
    };
    let rc = cam.resolve(&g.box_corners([d; 3])).unwrap();
    let img = render_mesh(&mesh, &rc, &Shading::default(), &Exec::default()).unwrap();
    let ray = rc.ray(32.0, 32.0);
    let hit = ray.origin + ray.dir * img.depth[centre] as f64;
    assert!((hit.z - 3.0).abs() < 0.3, "hit {hit:?}");
}
