//! Clipping: an axis-aligned crop box and up to six clip planes, in world coordinates.
//!
//! Clipping shortens each ray's interval inside the volume before any sample is taken, so it
//! works the same for every mode, and samples keep their places on the ray (`t_k = (k + s)
//! step`); the end samples stand for the pieces up to the clip surfaces, as they do at the
//! box faces, so a clipped line integral is exact for a constant field.

use glam::{DMat3, DVec3};

use crate::error::{ensure_param, Result};
use crate::volume::Geometry;

/// Most clip planes a render takes (besides the crop box).
pub const MAX_CLIP_PLANES: usize = 6;

/// A plane through `point`; the half-space the `normal` points into is kept.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClipPlane {
    /// A world point on the plane.
    pub point: [f64; 3],
    /// Normal toward the kept side (any non-zero length).
    pub normal: [f64; 3],
}

/// What of the volume is drawn: the part inside `crop` (world `[min, max]` per axis x, y, z)
/// and on the kept side of every plane.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Clipping {
    /// World-axis-aligned box `[[x0, y0, z0], [x1, y1, z1]]`.
    pub crop: Option<[[f64; 3]; 2]>,
    /// Clip planes.
    pub planes: [Option<ClipPlane>; MAX_CLIP_PLANES],
}

impl Clipping {
    /// Whether anything is clipped.
    pub fn is_empty(&self) -> bool {
        self.crop.is_none() && self.planes.iter().all(Option::is_none)
    }

    /// Check every plane and the box; the error names the parameter.
    pub fn validate(&self) -> Result<()> {
        if let Some([lo, hi]) = self.crop {
            ensure_param!(
                lo.iter().chain(hi.iter()).all(|v| v.is_finite()),
                "crop",
                "must be finite, got {lo:?}..{hi:?}"
            );
            ensure_param!(
                (0..3).all(|a| lo[a] <= hi[a]),
                "crop",
                "each minimum must not exceed its maximum, got {lo:?}..{hi:?}"
            );
        }
        for p in self.planes.iter().flatten() {
            ensure_param!(
                p.point.iter().chain(p.normal.iter()).all(|v| v.is_finite()),
                "clip_plane",
                "point and normal must be finite"
            );
            ensure_param!(
                DVec3::from_array(p.normal).length() > 0.0,
                "clip_plane",
                "normal must not be zero"
            );
        }
        Ok(())
    }

    /// The kept half-spaces `n . i + c >= 0` in the index space of `geometry`.
    pub(crate) fn half_spaces(&self, geometry: &Geometry) -> Vec<[f64; 4]> {
        let m: DMat3 = geometry.index_to_world_linear();
        let origin = DVec3::from_array(geometry.origin);
        // World n . (origin + M i - p) >= 0  <=>  (M^T n) . i + n . (origin - p) >= 0.
        let to_index = |normal: DVec3, point: DVec3| -> [f64; 4] {
            let n = m.transpose() * normal;
            [n.x, n.y, n.z, normal.dot(origin - point)]
        };
        let mut out = Vec::new();
        if let Some([lo, hi]) = self.crop {
            for a in 0..3 {
                let mut e = DVec3::ZERO;
                e[a] = 1.0;
                out.push(to_index(e, DVec3::from_array(lo)));
                out.push(to_index(-e, DVec3::from_array(hi)));
            }
        }
        for p in self.planes.iter().flatten() {
            let n = DVec3::from_array(p.normal).normalize();
            out.push(to_index(n, DVec3::from_array(p.point)));
        }
        out
    }
}

/// Shrink `[t0, t1]` of the index-space ray `o + t d` to the part inside every half-space;
/// `None` when nothing is left.
#[inline]
pub(crate) fn clip_interval(
    half_spaces: &[[f64; 4]],
    o: [f64; 3],
    d: [f64; 3],
    mut t0: f64,
    mut t1: f64,
) -> Option<(f64, f64)> {
    for h in half_spaces {
        let at0 = h[0] * o[0] + h[1] * o[1] + h[2] * o[2] + h[3];
        let slope = h[0] * d[0] + h[1] * d[1] + h[2] * d[2];
        if slope == 0.0 {
            if at0 < 0.0 {
                return None;
            }
            continue;
        }
        let t = -at0 / slope;
        if slope > 0.0 {
            t0 = t0.max(t);
        } else {
            t1 = t1.min(t);
        }
        if t1 <= t0 {
            return None;
        }
    }
    Some((t0, t1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plane_keeps_the_side_its_normal_points_to() {
        let g = Geometry::default();
        let c = Clipping {
            planes: [
                Some(ClipPlane {
                    point: [5.0, 0.0, 0.0],
                    normal: [2.0, 0.0, 0.0],
                }),
                None,
                None,
                None,
                None,
                None,
            ],
            ..Default::default()
        };
        let h = c.half_spaces(&g);
        let (a, b) = clip_interval(&h, [0.0; 3], [1.0, 0.0, 0.0], 0.0, 10.0).unwrap();
        assert_eq!((a, b), (5.0, 10.0));
        // Parallel to the plane: all kept on the kept side, nothing on the other.
        assert!(clip_interval(&h, [6.0, 0.0, 0.0], [0.0, 1.0, 0.0], 0.0, 10.0).is_some());
        assert!(clip_interval(&h, [4.0, 0.0, 0.0], [0.0, 1.0, 0.0], 0.0, 10.0).is_none());
    }

    #[test]
    fn crop_box_in_world_units_with_spacing_and_origin() {
        let g = Geometry::new(
            [2.0, 1.0, 1.0],
            [10.0, 0.0, 0.0],
            Geometry::default().direction,
        )
        .unwrap();
        let c = Clipping {
            crop: Some([[14.0, -1e9, -1e9], [18.0, 1e9, 1e9]]),
            ..Default::default()
        };
        let h = c.half_spaces(&g);
        // World x = 10 + 2 i: 14..18 is index 2..4.
        let (a, b) = clip_interval(&h, [0.0; 3], [1.0, 0.0, 0.0], -100.0, 100.0).unwrap();
        assert!(
            (a - 2.0).abs() < 1e-12 && (b - 4.0).abs() < 1e-12,
            "{a} {b}"
        );
    }

    #[test]
    fn bad_clipping_is_named() {
        let mut c = Clipping {
            crop: Some([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]]),
            ..Default::default()
        };
        assert!(c.validate().unwrap_err().to_string().contains("`crop`"));
        c.crop = None;
        c.planes[0] = Some(ClipPlane {
            point: [0.0; 3],
            normal: [0.0; 3],
        });
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("`clip_plane`"));
    }
}
