//! Images and geometry together (hybrid rendering): the over operator on premultiplied RGBA,
//! a mesh inside a semi-transparent volume, and the volume's bounding box and axes drawn over
//! a render, hidden where the volume in front is opaque.
//!
//! Depths everywhere are ray parameters (world distance from the eye, or from the eye plane of
//! a parallel camera), as in the ray caster's depth maps and the rasterizer's z-buffer, so the
//! pieces meet exactly.

use glam::DVec3;

use crate::camera::{Camera, ResolvedCamera};
use crate::error::{ensure_param, Result};
use crate::mesh::MeshImage;
use crate::render::look::{Look, RgbaImage};
use crate::render::render_rgba_until;
use crate::render::RenderSettings;
use crate::volume::AnyVolume;

/// `front` over `back`, premultiplied RGBA of equal size: `front + (1 - front.a) * back`.
pub fn over(front: &[f32], back: &[f32]) -> Result<Vec<f32>> {
    ensure_param!(
        front.len() == back.len() && front.len().is_multiple_of(4),
        "images",
        "must be RGBA of the same size, got {} and {} values",
        front.len(),
        back.len()
    );
    Ok(front
        .chunks_exact(4)
        .zip(back.chunks_exact(4))
        .flat_map(|(f, b)| {
            let k = 1.0 - f[3];
            [
                f[0] + k * b[0],
                f[1] + k * b[1],
                f[2] + k * b[2],
                f[3] + k * b[3],
            ]
        })
        .collect())
}

impl RgbaImage {
    /// Lay `back` (what lies behind, e.g. the partial image of the bricks further along every
    /// ray) under this image, in place: the over operator. The depth is this image's where it
    /// has one, else `back`'s.
    pub fn over(&mut self, back: &RgbaImage) -> Result<()> {
        ensure_param!(
            self.depth.len() == back.depth.len() && self.rgba.len() == back.rgba.len(),
            "partial",
            "images of different sizes cannot be composited"
        );
        self.rgba = over(&self.rgba, &back.rgba)?;
        for (d, &b) in self.depth.iter_mut().zip(&back.depth) {
            if d.is_nan() {
                *d = b;
            }
        }
        Ok(())
    }
}

/// The volume rendered in front of `mesh` (each ray stops at the mesh's depth), composited
/// over the mesh: a surface seen through semi-transparent material. The depth is the nearer
/// of the two.
pub fn render_with_mesh(
    volume: &AnyVolume<'_>,
    camera: &Camera,
    settings: &RenderSettings,
    look: &Look,
    mesh: &MeshImage,
) -> Result<RgbaImage> {
    let front = render_rgba_until(volume, camera, settings, look, Some(&mesh.depth))?;
    let rgba = over(&front.rgba, &mesh.rgba)?;
    let depth = front
        .depth
        .iter()
        .zip(&mesh.depth)
        .map(|(&a, &b)| if a.is_nan() { b } else { a })
        .collect();
    Ok(RgbaImage {
        rgba,
        depth,
        camera: front.camera,
    })
}

/// Colours of the box overlay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxStyle {
    /// The nine edges that are not axes.
    pub edges: [f32; 3],
    /// The edges along the volume's x, y and z axes from the corner of voxel (0, 0, 0).
    pub axes: [[f32; 3]; 3],
}

impl Default for BoxStyle {
    fn default() -> Self {
        BoxStyle {
            edges: [0.8, 0.8, 0.8],
            axes: [[1.0, 0.2, 0.2], [0.2, 1.0, 0.2], [0.3, 0.5, 1.0]],
        }
    }
}

/// Where world point `p` lands: (column, row) of pixel-centre coordinates and its ray
/// parameter, or `None` behind the eye.
fn project(camera: &ResolvedCamera, p: DVec3) -> Option<(f64, f64, f64)> {
    let rel = p - camera.eye;
    let (x, y, z) = (
        rel.dot(camera.right),
        rel.dot(camera.up),
        rel.dot(camera.forward),
    );
    let (u, v, t) = if camera.perspective {
        if z <= 0.0 {
            return None;
        }
        (x / z, y / z, rel.length())
    } else {
        (x, y, z)
    };
    let col = u / camera.pixel + camera.width as f64 / 2.0 - 0.5;
    let row = camera.height as f64 / 2.0 - 0.5 - v / camera.pixel;
    Some((col, row, t))
}

/// Draw the twelve edges of the box with `corners` (as [`crate::Geometry::box_corners`] orders
/// them) into `image`, one pixel wide, where no opaque volume lies in front: a line point at
/// ray parameter `t` is hidden where `depth` (the volume's, NaN for none) is smaller.
pub fn draw_box(image: &mut RgbaImage, corners: &[DVec3; 8], style: &BoxStyle) -> Result<()> {
    let cam = image.camera;
    let (w, h) = (cam.width, cam.height);
    ensure_param!(
        image.rgba.len() == w * h * 4 && image.depth.len() == w * h,
        "image",
        "buffers do not match its camera"
    );
    for a in 0..8usize {
        for bit in [1usize, 2, 4] {
            if a & bit != 0 {
                continue;
            }
            let b = a | bit;
            let color = if a == 0 {
                style.axes[bit.trailing_zeros() as usize]
            } else {
                style.edges
            };
            let (p, q) = (corners[a], corners[b]);
            let reach = match (project(&cam, p), project(&cam, q)) {
                (Some(x), Some(y)) => (x.0 - y.0).abs() + (x.1 - y.1).abs(),
                _ => (w + h) as f64,
            };
            let n = (reach * 2.0).ceil().min(4.0 * (w + h) as f64) as usize + 1;
            for k in 0..=n {
                let f = k as f64 / n as f64;
                let Some((x, y, t)) = project(&cam, p + (q - p) * f) else {
                    continue;
                };
                let (col, row) = (x.round(), y.round());
                if col < 0.0 || row < 0.0 || col >= w as f64 || row >= h as f64 {
                    continue;
                }
                let i = row as usize * w + col as usize;
                let front = image.depth[i];
                if !front.is_nan() && (front as f64) < t {
                    continue;
                }
                image.rgba[i * 4..i * 4 + 4].copy_from_slice(&[color[0], color[1], color[2], 1.0]);
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn over_is_front_plus_what_it_lets_through() {
        let out = over(&[0.2, 0.0, 0.0, 0.5], &[0.0, 0.6, 0.0, 1.0]).unwrap();
        assert_eq!(out, vec![0.2, 0.3, 0.0, 1.0]);
        assert!(over(&[0.0; 4], &[0.0; 8]).is_err());
    }
}
