//! Blinn-Phong lighting of volume samples and ray-cast surfaces.
//!
//! Lighting is two-sided: the normal is turned to face the viewer first, so a boundary looks
//! the same from both sides. The default light is a headlight (from the eye); a fixed world
//! direction can be set instead.

use glam::DVec3;

use crate::error::{ensure_param, Result};

/// Blinn-Phong weights and the light.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lighting {
    /// Ambient weight.
    pub ambient: f32,
    /// Diffuse weight.
    pub diffuse: f32,
    /// Specular weight.
    pub specular: f32,
    /// Specular exponent.
    pub shininess: f32,
    /// World direction from the scene toward the light; `None` is a headlight.
    pub direction: Option<[f64; 3]>,
}

impl Default for Lighting {
    fn default() -> Self {
        Lighting {
            ambient: 0.2,
            diffuse: 0.7,
            specular: 0.3,
            shininess: 40.0,
            direction: None,
        }
    }
}

impl Lighting {
    /// Check the weights and the direction; the error names the parameter.
    pub fn validate(&self) -> Result<()> {
        for (name, w) in [
            ("ambient", self.ambient),
            ("diffuse", self.diffuse),
            ("specular", self.specular),
        ] {
            ensure_param!(
                w.is_finite() && w >= 0.0,
                name,
                "must be finite and >= 0, got {w}"
            );
        }
        ensure_param!(
            self.shininess.is_finite() && self.shininess > 0.0,
            "shininess",
            "must be positive, got {}",
            self.shininess
        );
        if let Some(d) = self.direction {
            let v = DVec3::from_array(d);
            ensure_param!(
                v.is_finite() && v.length() > 0.0,
                "light",
                "direction must be finite and non-zero, got {d:?}"
            );
        }
        Ok(())
    }
}

/// Lighting fixed for one render: unit vectors toward the viewer, the light and halfway.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Lights {
    lighting: Lighting,
    view: DVec3,
    light: DVec3,
    half: DVec3,
}

impl Lights {
    /// For a camera looking along `forward`.
    pub(crate) fn new(lighting: &Lighting, forward: DVec3) -> Self {
        let view = -forward;
        let light = lighting
            .direction
            .map_or(view, |d| DVec3::from_array(d).normalize());
        let half = (view + light).normalize_or(view);
        Lights {
            lighting: *lighting,
            view,
            light,
            half,
        }
    }

    /// The ambient-plus-diffuse factor and the specular term for unit normal `n` (zero for a
    /// zero normal: ambient only).
    #[inline]
    pub(crate) fn terms(&self, n: DVec3) -> (f32, f32) {
        let l = &self.lighting;
        if n == DVec3::ZERO {
            return (l.ambient, 0.0);
        }
        let n = if n.dot(self.view) < 0.0 { -n } else { n };
        let ndl = n.dot(self.light).max(0.0) as f32;
        let spec = if ndl > 0.0 {
            (n.dot(self.half).max(0.0) as f32).powf(l.shininess)
        } else {
            0.0
        };
        (l.ambient + l.diffuse * ndl, l.specular * spec)
    }

    /// Lit straight colour `c` (each channel at most 1).
    #[inline]
    pub(crate) fn color(&self, c: [f32; 3], n: DVec3) -> [f32; 3] {
        let (k, s) = self.terms(n);
        c.map(|x| (x * k + s).min(1.0))
    }

    /// Lit premultiplied colour `c` (each channel at most its alpha).
    #[inline]
    pub(crate) fn premultiplied(&self, c: [f32; 4], n: DVec3) -> [f32; 4] {
        let (k, s) = self.terms(n);
        let a = c[3];
        [
            (c[0] * k + s * a).min(a),
            (c[1] * k + s * a).min(a),
            (c[2] * k + s * a).min(a),
            a,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headlight_is_two_sided_and_a_side_light_darkens_a_facing_normal() {
        let head = Lights::new(&Lighting::default(), DVec3::Z);
        let (front, s) = head.terms(-DVec3::Z);
        let (back, _) = head.terms(DVec3::Z);
        assert!((front - 0.9).abs() < 1e-6 && (back - 0.9).abs() < 1e-6 && (s - 0.3).abs() < 1e-6);
        let side = Lights::new(
            &Lighting {
                direction: Some([1.0, 0.0, 0.0]),
                ..Default::default()
            },
            DVec3::Z,
        );
        let (k, _) = side.terms(-DVec3::Z);
        assert!((k - 0.2).abs() < 1e-6, "only ambient: {k}");
        let (k, _) = side.terms(DVec3::X);
        assert!((k - 0.9).abs() < 1e-6);
    }
}
