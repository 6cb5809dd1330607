//! A triangle rasterizer with a z-buffer and Gouraud shading, under the volume renderer's
//! camera, so that a mesh and a volume render of the same data line up pixel for pixel.
//!
//! Pixel centres are sampled exactly as the ray caster samples them (see [`crate::camera`]);
//! a pixel is covered when its centre lies inside the projected triangle, with the top-left
//! rule on shared edges, so neighbouring triangles never both cover a pixel nor both miss it.
//! Depth is the ray parameter of the surface point, as in the ray caster's depth maps. Ties in
//! depth go to the lower triangle index, so the image does not depend on the thread count.

use glam::DVec3;
use rayon::prelude::*;

use crate::camera::ResolvedCamera;
use crate::error::{ensure_param, Result};
use crate::exec::Exec;
use crate::mesh::Mesh;

/// Blinn-Phong lighting of a surface under a headlight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shading {
    /// Surface colour, linear RGB in `[0, 1]`.
    pub color: [f32; 3],
    /// Ambient weight.
    pub ambient: f32,
    /// Diffuse weight.
    pub diffuse: f32,
    /// Specular weight.
    pub specular: f32,
    /// Specular exponent.
    pub shininess: f32,
}

impl Default for Shading {
    fn default() -> Self {
        Shading {
            color: [0.9, 0.85, 0.75],
            ambient: 0.15,
            diffuse: 0.75,
            specular: 0.25,
            shininess: 40.0,
        }
    }
}

/// A rendered mesh: premultiplied RGBA per pixel (alpha 1 where covered) and depth (NaN where
/// empty), row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshImage {
    /// `height * width * 4` premultiplied RGBA.
    pub rgba: Vec<f32>,
    /// `height * width` ray parameters of the visible surface.
    pub depth: Vec<f32>,
}

struct Projected {
    /// Pixel coordinates: x = column, y = row (of pixel centres), and depth along forward.
    x: f64,
    y: f64,
    z: f64,
    color: [f32; 3],
}

/// Rasterize `mesh` seen by `camera`.
pub fn render_mesh(
    mesh: &Mesh,
    camera: &ResolvedCamera,
    shading: &Shading,
    exec: &Exec,
) -> Result<MeshImage> {
    for (name, w) in [
        ("ambient", shading.ambient),
        ("diffuse", shading.diffuse),
        ("specular", shading.specular),
    ] {
        ensure_param!(
            w.is_finite() && w >= 0.0,
            name,
            "must be finite and >= 0, got {w}"
        );
    }
    ensure_param!(
        shading.shininess.is_finite() && shading.shininess > 0.0,
        "shininess",
        "must be positive"
    );
    let n_v = mesh.vertices.len() as u32;
    ensure_param!(
        mesh.triangles.iter().all(|t| t.iter().all(|&v| v < n_v)),
        "mesh",
        "a triangle refers to a vertex that does not exist"
    );
    let (w, h) = (camera.width, camera.height);
    let light = -camera.forward;
    let project = |v: usize| -> Projected {
        let p = DVec3::from_array(mesh.vertices[v]) - camera.eye;
        let (x, y, z) = (p.dot(camera.right), p.dot(camera.up), p.dot(camera.forward));
        let (u, vv) = if camera.perspective {
            (x / z, y / z)
        } else {
            (x, y)
        };
        let n = mesh.normals.get(v).map_or(DVec3::ZERO, |n| {
            DVec3::new(n[0] as f64, n[1] as f64, n[2] as f64)
        });
        // Two-sided lighting: the headlight sees both faces of an open surface alike.
        let ndl = n.dot(light).abs() as f32;
        let spec = if ndl > 0.0 {
            ndl.powf(shading.shininess)
        } else {
            0.0
        };
        let c = shading.color.map(|c| {
            (c * (shading.ambient + shading.diffuse * ndl) + shading.specular * spec).min(1.0)
        });
        Projected {
            x: u / camera.pixel + w as f64 / 2.0 - 0.5,
            y: h as f64 / 2.0 - 0.5 - vv / camera.pixel,
            z,
            color: c,
        }
    };
    let verts: Vec<Projected> = (0..mesh.vertices.len()).map(project).collect();
    // Each row's triangles, in triangle order.
    let mut rows: Vec<Vec<u32>> = vec![Vec::new(); h];
    for (ti, t) in mesh.triangles.iter().enumerate() {
        let ys = t.map(|v| verts[v as usize].y);
        let lo = ys[0].min(ys[1]).min(ys[2]).ceil().max(0.0);
        let hi = ys[0].max(ys[1]).max(ys[2]).floor().min(h as f64 - 1.0);
        if lo.is_finite() && hi.is_finite() && lo <= hi {
            for r in lo as usize..=hi as usize {
                rows[r].push(ti as u32);
            }
        }
    }
    let run = || {
        let mut rgba = vec![0f32; w * h * 4];
        let mut depth = vec![f32::NAN; w * h];
        rgba.par_chunks_mut(w * 4)
            .zip(depth.par_chunks_mut(w))
            .enumerate()
            .for_each(|(row, (line, dline))| {
                let yc = row as f64;
                let mut zbuf = vec![(f64::INFINITY, u32::MAX); w];
                for (ti, t) in mesh.triangles.iter().enumerate() {
                    let [a, b, c] = t.map(|v| &verts[v as usize]);
                    if camera.perspective && (a.z <= 0.0 || b.z <= 0.0 || c.z <= 0.0) {
                        continue; // behind the eye: clipped whole
                    }
                    if yc < a.y.min(b.y).min(c.y) || yc > a.y.max(b.y).max(c.y) {
                        continue;
                    }
                    let area = (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
                    if area == 0.0 {
                        continue;
                    }
                    let x0 = a.x.min(b.x).min(c.x).ceil().max(0.0) as usize;
                    let x1 = (a.x.max(b.x).max(c.x).floor() as i64).min(w as i64 - 1);
                    for col in x0..=(x1.max(-1) as usize).min(w.saturating_sub(1)) {
                        if (col as i64) > x1 {
                            break;
                        }
                        let xc = col as f64;
                        let edge = |p: &Projected, q: &Projected| {
                            (q.x - p.x) * (yc - p.y) - (q.y - p.y) * (xc - p.x)
                        };
                        let (mut w0, mut w1, mut w2) = (edge(b, c), edge(c, a), edge(a, b));
                        if area < 0.0 {
                            (w0, w1, w2) = (-w0, -w1, -w2);
                        }
                        let inside = |wv: f64, p: &Projected, q: &Projected| {
                            // Top-left rule: an edge exactly through the centre counts for one side only.
                            wv > 0.0
                                || (wv == 0.0
                                    && ((q.y - p.y) * area.signum() < 0.0
                                        || (q.y == p.y && (q.x - p.x) * area.signum() > 0.0)))
                        };
                        if !(inside(w0, b, c) && inside(w1, c, a) && inside(w2, a, b)) {
                            continue;
                        }
                        let s = w0 + w1 + w2;
                        let (l0, l1, l2) = (w0 / s, w1 / s, w2 / s);
                        // Depth along forward: linear in screen space for parallel projection,
                        // 1/z linear for perspective.
                        let (z, k) = if camera.perspective {
                            let inv = l0 / a.z + l1 / b.z + l2 / c.z;
                            (1.0 / inv, [l0 / a.z / inv, l1 / b.z / inv, l2 / c.z / inv])
                        } else {
                            (l0 * a.z + l1 * b.z + l2 * c.z, [l0, l1, l2])
                        };
                        let best = &mut zbuf[col];
                        if z < best.0 || (z == best.0 && (ti as u32) < best.1) {
                            *best = (z, ti as u32);
                            for ch in 0..3 {
                                line[col * 4 + ch] = (k[0] * a.color[ch] as f64
                                    + k[1] * b.color[ch] as f64
                                    + k[2] * c.color[ch] as f64)
                                    as f32;
                            }
                            line[col * 4 + 3] = 1.0;
                            // The ray parameter: forward distance over the ray's cosine with forward.
                            let ray = camera.ray(yc, xc);
                            let t = if camera.perspective {
                                z / ray.dir.dot(camera.forward)
                            } else {
                                z
                            };
                            dline[col] = t as f32;
                        }
                    }
                }
            });
        MeshImage { rgba, depth }
    };
    exec.run(run)
}
