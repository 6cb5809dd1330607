//! Cameras: orientation, projection and the pixel-to-ray mapping.
//!
//! # Conventions
//!
//! A camera frame is `(right, up, back)`, right-handed; the camera looks along
//! `forward = -back`. The image has `height` rows and `width` columns, row 0 at the top.
//! Pixel `(row, col)` is sampled at its centre:
//!
//! ```text
//! u = (col + 0.5 - width / 2) * pixel      v = (height / 2 - row - 0.5) * pixel
//! orthographic: origin = eye + u * right + v * up,  dir = forward
//! perspective:  origin = eye,  dir = normalize(forward + u * right + v * up)
//! ```
//!
//! where `pixel` is a world length (orthographic: `view_width / width`) or a tangent per pixel
//! (perspective: `2 tan(fov / 2) / height`, the vertical field of view). Zoom divides `pixel`.
//!
//! Orientation:
//!
//! - **Orbit** (`azimuth`, `elevation`, `roll`, degrees). At zero the camera looks along `+z`
//!   with `right = +x` and `up = -y`, so the picture is laid out like `array.max(axis=0)` of a
//!   `[z, y, x]` array: x to the right, y downward. Azimuth turns the camera about its up axis,
//!   positive moves the eye toward `+right` (azimuth 90 looks from `+x`); elevation then tilts
//!   it about its right axis, positive moves the eye toward `+up` (elevation -90 looks from
//!   `+y`); roll last turns the picture about the viewing axis, positive counterclockwise.
//! - **Rotations** (`x`, `y`, `z`, degrees): the volume turns about the world x, then y, then z
//!   axis through the target (right-hand rule), seen by the camera at orbit zero.
//! - **Look-at** (`eye`, `target`, `up`): `forward = normalize(target - eye)`,
//!   `right = normalize(forward x up)`, `up' = right x forward`.
//!
//! Framing: the target defaults to the box centre. Orthographic views without `view_width` fit
//! the projected box of the volume into the image; orbit and rotation cameras put the eye at
//! twice the bounding-sphere radius from the target (perspective: far enough that the sphere
//! fits the field of view). Rays start at the eye (perspective) or on the plane through the eye
//! perpendicular to `forward` (orthographic), so depths are distances from there.

use glam::{DMat3, DVec3};

use crate::error::{ensure_param, Result};
use crate::ray::Ray;

/// Largest image side, in pixels.
pub const MAX_IMAGE_SIDE: usize = 16384;
/// Largest image, in pixels (a 8192 x 8192 poster); larger ones would take gigabytes.
pub const MAX_IMAGE_PIXELS: usize = 1 << 26;

/// Parallel or central projection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Projection {
    /// Parallel rays, as in classic X-ray and MIP renderers.
    Orthographic,
    /// Rays through one eye point; `fov_deg` is the vertical field of view.
    Perspective {
        /// Vertical field of view in degrees, in `(0, 180)`.
        fov_deg: f64,
    },
}

/// How the camera is turned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Orientation {
    /// Orbit about the target, degrees.
    Orbit {
        /// About the camera's up axis.
        azimuth: f64,
        /// About the camera's right axis, after azimuth.
        elevation: f64,
        /// About the viewing axis, last; positive turns the picture counterclockwise.
        roll: f64,
    },
    /// The volume turned about world x, then y, then z, degrees.
    Rotations {
        /// First, about world x.
        x: f64,
        /// Second, about world y.
        y: f64,
        /// Last, about world z.
        z: f64,
    },
    /// An explicit eye, target and up vector, world coordinates.
    LookAt {
        /// The eye position.
        eye: [f64; 3],
        /// The point looked at.
        target: [f64; 3],
        /// The world direction that shows upward.
        up: [f64; 3],
    },
}

/// What the caller asks for; [`Camera::resolve`] turns it into rays for one volume.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Parallel or central projection.
    pub projection: Projection,
    /// How the camera is turned.
    pub orientation: Orientation,
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Magnification, `> 0`; 2 shows half the width.
    pub zoom: f64,
    /// World units across the image at the target; `None` fits the volume.
    pub view_width: Option<f64>,
    /// The point looked at for orbit and rotations; `None` is the box centre.
    pub target: Option<[f64; 3]>,
}

impl Camera {
    /// An orthographic orbit camera at `azimuth`, `elevation` (degrees) of `width x height`.
    pub fn orbit(azimuth: f64, elevation: f64, width: usize, height: usize) -> Self {
        Camera {
            projection: Projection::Orthographic,
            orientation: Orientation::Orbit {
                azimuth,
                elevation,
                roll: 0.0,
            },
            width,
            height,
            zoom: 1.0,
            view_width: None,
            target: None,
        }
    }

    /// Check every field; the error names the parameter.
    pub fn validate(&self) -> Result<()> {
        for (name, n) in [("width", self.width), ("height", self.height)] {
            ensure_param!(
                (1..=MAX_IMAGE_SIDE).contains(&n),
                name,
                "must be between 1 and {MAX_IMAGE_SIDE} pixels, got {n}"
            );
        }
        ensure_param!(
            self.width * self.height <= MAX_IMAGE_PIXELS,
            "size",
            "{}x{} is {} pixels, above the limit of {MAX_IMAGE_PIXELS}",
            self.width,
            self.height,
            self.width * self.height
        );
        ensure_param!(
            self.zoom.is_finite() && self.zoom > 0.0,
            "zoom",
            "must be finite and positive, got {}",
            self.zoom
        );
        if let Some(w) = self.view_width {
            ensure_param!(
                w.is_finite() && w > 0.0,
                "view_width",
                "must be finite and positive, got {w}"
            );
        }
        if let Some(t) = self.target {
            ensure_param!(
                t.iter().all(|v| v.is_finite()),
                "target",
                "must be finite, got {t:?}"
            );
        }
        if let Projection::Perspective { fov_deg } = self.projection {
            ensure_param!(
                fov_deg.is_finite() && fov_deg > 0.0 && fov_deg < 180.0,
                "fov",
                "must be between 0 and 180 degrees (exclusive), got {fov_deg}"
            );
        }
        match self.orientation {
            Orientation::Orbit {
                azimuth,
                elevation,
                roll,
            } => {
                for (name, a) in [
                    ("azimuth", azimuth),
                    ("elevation", elevation),
                    ("roll", roll),
                ] {
                    ensure_param!(a.is_finite(), name, "must be a finite angle, got {a}");
                }
            }
            Orientation::Rotations { x, y, z } => {
                for (name, a) in [("rotate_x", x), ("rotate_y", y), ("rotate_z", z)] {
                    ensure_param!(a.is_finite(), name, "must be a finite angle, got {a}");
                }
            }
            Orientation::LookAt { eye, target, up } => {
                for (name, v) in [("eye", eye), ("target", target), ("up", up)] {
                    ensure_param!(v.iter().all(|c| c.is_finite()), name, "must be finite");
                }
                let f = DVec3::from_array(target) - DVec3::from_array(eye);
                ensure_param!(f.length() > 1e-12, "eye", "must differ from the target");
                let u = DVec3::from_array(up);
                ensure_param!(
                    f.normalize().cross(u).length() > 1e-9 * u.length().max(1e-300),
                    "up",
                    "must not be zero or parallel to the viewing direction"
                );
            }
        }
        Ok(())
    }

    /// The camera frame `(right, up, back)` as matrix columns.
    pub fn frame(&self) -> DMat3 {
        let r0 = DMat3::from_cols(DVec3::X, -DVec3::Y, -DVec3::Z);
        match self.orientation {
            Orientation::Orbit {
                azimuth,
                elevation,
                roll,
            } => {
                r0 * DMat3::from_rotation_y(azimuth.to_radians())
                    * DMat3::from_rotation_x(-elevation.to_radians())
                    * DMat3::from_rotation_z(-roll.to_radians())
            }
            Orientation::Rotations { x, y, z } => {
                let m = DMat3::from_rotation_z(z.to_radians())
                    * DMat3::from_rotation_y(y.to_radians())
                    * DMat3::from_rotation_x(x.to_radians());
                m.transpose() * r0
            }
            Orientation::LookAt { eye, target, up } => {
                let f = (DVec3::from_array(target) - DVec3::from_array(eye)).normalize();
                let r = f.cross(DVec3::from_array(up)).normalize();
                let u = r.cross(f);
                DMat3::from_cols(r, u, -f)
            }
        }
    }

    /// Rays for a volume whose world box has `corners` (see [`crate::Geometry::box_corners`]).
    pub fn resolve(&self, corners: &[DVec3; 8]) -> Result<ResolvedCamera> {
        self.validate()?;
        let frame = self.frame();
        let (right, up, forward) = (frame.col(0), frame.col(1), -frame.col(2));
        let center = corners.iter().copied().sum::<DVec3>() / 8.0;
        let target = match self.orientation {
            Orientation::LookAt { target, .. } => DVec3::from_array(target),
            _ => self.target.map(DVec3::from_array).unwrap_or(center),
        };
        let radius = corners
            .iter()
            .map(|c| (*c - target).length())
            .fold(0.0, f64::max);
        let (w, h) = (self.width as f64, self.height as f64);
        let explicit_eye = match self.orientation {
            Orientation::LookAt { eye, .. } => Some(DVec3::from_array(eye)),
            _ => None,
        };
        let (eye, pixel) = match self.projection {
            Projection::Orthographic => {
                let view_width = self.view_width.unwrap_or_else(|| {
                    let (mut mu, mut mv) = (0.0f64, 0.0f64);
                    for c in corners {
                        mu = mu.max((*c - target).dot(right).abs());
                        mv = mv.max((*c - target).dot(up).abs());
                    }
                    (2.0 * mu).max(2.0 * mv * w / h).max(1e-12)
                });
                let eye = explicit_eye.unwrap_or(target - forward * (2.0 * radius).max(1e-9));
                (eye, view_width / w / self.zoom)
            }
            Projection::Perspective { fov_deg } => {
                let tan_y = (fov_deg.to_radians() / 2.0).tan();
                let tan_x = tan_y * w / h;
                let fit_dist = radius / tan_y.min(tan_x).atan().sin();
                let eye = explicit_eye.unwrap_or(target - forward * fit_dist);
                let pixel = match self.view_width {
                    Some(vw) => vw / w / (target - eye).length().max(1e-12),
                    None => 2.0 * tan_y / h,
                };
                (eye, pixel / self.zoom)
            }
        };
        Ok(ResolvedCamera {
            perspective: matches!(self.projection, Projection::Perspective { .. }),
            right,
            up,
            forward,
            eye,
            pixel,
            width: self.width,
            height: self.height,
        })
    }
}

/// A camera fixed for one volume: generates the ray of every pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResolvedCamera {
    /// Central (true) or parallel (false) projection.
    pub perspective: bool,
    /// World direction of the image's +column axis.
    pub right: DVec3,
    /// World direction of the image's -row axis.
    pub up: DVec3,
    /// Viewing direction.
    pub forward: DVec3,
    /// The eye; for parallel projection a point of the plane where rays start.
    pub eye: DVec3,
    /// Pixel size: world units (orthographic) or tangent at unit distance (perspective).
    pub pixel: f64,
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
}

impl ResolvedCamera {
    /// The ray through the centre of pixel `(row, col)`; `row` may be fractional.
    #[inline]
    pub fn ray(&self, row: f64, col: f64) -> Ray {
        let u = (col + 0.5 - self.width as f64 / 2.0) * self.pixel;
        let v = (self.height as f64 / 2.0 - row - 0.5) * self.pixel;
        if self.perspective {
            Ray {
                origin: self.eye,
                dir: (self.forward + self.right * u + self.up * v).normalize(),
            }
        } else {
            Ray {
                origin: self.eye + self.right * u + self.up * v,
                dir: self.forward,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam(orientation: Orientation) -> Camera {
        Camera {
            orientation,
            ..Camera::orbit(0.0, 0.0, 8, 8)
        }
    }

    fn close(a: DVec3, b: DVec3) -> bool {
        (a - b).length() < 1e-12
    }

    #[test]
    fn orbit_zero_is_array_layout() {
        let f = cam(Orientation::Orbit {
            azimuth: 0.0,
            elevation: 0.0,
            roll: 0.0,
        })
        .frame();
        assert!(close(f.col(0), DVec3::X) && close(f.col(1), -DVec3::Y));
        assert!(close(-f.col(2), DVec3::Z));
    }

    #[test]
    fn azimuth_90_looks_from_plus_x_and_elevation_minus_90_from_plus_y() {
        let f = cam(Orientation::Orbit {
            azimuth: 90.0,
            elevation: 0.0,
            roll: 0.0,
        })
        .frame();
        assert!(close(f.col(2), DVec3::X), "back {:?}", f.col(2));
        assert!(close(f.col(1), -DVec3::Y));
        let f = cam(Orientation::Orbit {
            azimuth: 0.0,
            elevation: -90.0,
            roll: 0.0,
        })
        .frame();
        assert!(close(f.col(2), DVec3::Y), "back {:?}", f.col(2));
        // Positive roll turns the picture counterclockwise: the camera's right tilts down.
        let f = cam(Orientation::Orbit {
            azimuth: 0.0,
            elevation: 0.0,
            roll: 90.0,
        })
        .frame();
        assert!(close(f.col(0), DVec3::Y), "right {:?}", f.col(0));
    }

    #[test]
    fn rotations_turn_the_volume_not_the_camera() {
        // Turning the volume +90 about y brings its +x side to face the camera's -z side,
        // which is what a camera orbiting to azimuth -90... sees; check with vectors instead:
        // a world point p of the rotated volume appears where R p appears to the default camera.
        let c = cam(Orientation::Rotations {
            x: 0.0,
            y: 90.0,
            z: 0.0,
        });
        let r = DMat3::from_rotation_y(90f64.to_radians());
        let f = c.frame();
        let f0 = cam(Orientation::Orbit {
            azimuth: 0.0,
            elevation: 0.0,
            roll: 0.0,
        })
        .frame();
        let p = DVec3::new(0.3, -0.2, 0.9);
        assert!(close(f.transpose() * p, f0.transpose() * (r * p)));
    }

    #[test]
    fn look_at_frame_and_validation() {
        let c = cam(Orientation::LookAt {
            eye: [0.0, 0.0, 10.0],
            target: [0.0; 3],
            up: [0.0, 1.0, 0.0],
        });
        let f = c.frame();
        assert!(
            close(-f.col(2), -DVec3::Z) && close(f.col(1), DVec3::Y) && close(f.col(0), DVec3::X)
        );
        let bad = cam(Orientation::LookAt {
            eye: [0.0; 3],
            target: [0.0, 0.0, 1.0],
            up: [0.0, 0.0, 2.0],
        });
        assert!(bad.validate().unwrap_err().to_string().contains("`up`"));
    }

    #[test]
    fn pixel_mapping_orthographic() {
        let corners = crate::Geometry::default().box_corners([10, 10, 10]);
        let mut c = Camera::orbit(0.0, 0.0, 4, 2);
        c.view_width = Some(8.0);
        let rc = c.resolve(&corners).unwrap();
        assert_eq!(rc.pixel, 2.0);
        let ray = rc.ray(0.0, 0.0);
        // Centre (4.5, 4.5, 4.5); top-left pixel centre is 3 units left and 1 unit up (up is -y).
        assert!((ray.origin.x - 1.5).abs() < 1e-12 && (ray.origin.y - 3.5).abs() < 1e-12);
        assert!(close(ray.dir, DVec3::Z));
    }

    #[test]
    fn bad_parameters_are_named() {
        let mut c = Camera::orbit(f64::NAN, 0.0, 8, 8);
        assert!(c.validate().unwrap_err().to_string().contains("`azimuth`"));
        c = Camera::orbit(0.0, 0.0, 0, 8);
        assert!(c.validate().unwrap_err().to_string().contains("`width`"));
        c = Camera::orbit(0.0, 0.0, 8, 8);
        c.zoom = -1.0;
        assert!(c.validate().unwrap_err().to_string().contains("`zoom`"));
    }
}
