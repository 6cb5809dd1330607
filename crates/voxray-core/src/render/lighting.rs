//! Blinn-Phong lighting of volume samples and ray-cast surfaces.
//!
//! Lighting is two-sided: the normal is turned to face the viewer first, so a boundary looks
//! the same from both sides. The default light is a headlight (from the eye); a fixed world
//! direction can be set instead.

use glam::{DVec3, Vec3};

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

/// Entries of the table of `x^shininess` over `[0, 1]`.
pub(crate) const SPECULAR_ENTRIES: usize = 4096;

/// The smallest specular power kept (2^-100): far from `f32`'s subnormals (below 2^-126),
/// interpolations and products of the table stay normal.
const SPECULAR_FLOOR: f64 = 7.888_609_052_210_118e-31;

/// Lighting fixed for one render: unit vectors toward the viewer, the light and halfway, and
/// `x^shininess`: by squaring for a whole shininess up to 64 (the usual ones; a few dependent
/// multiplies, no lookup), else tabled (a general power per sample costs more than the rest
/// of the shading).
#[derive(Debug, Clone)]
pub(crate) struct Lights {
    pub(crate) lighting: Lighting,
    pub(crate) view: Vec3,
    pub(crate) light: Vec3,
    pub(crate) half: Vec3,
    /// `SPECULAR_ENTRIES + 2` entries: the last repeats 1 so an interpolation at 1 stays in
    /// (none when `whole` is set).
    pub(crate) specular: Vec<f32>,
    /// For a whole shininess `n` up to 64: `n` and the cutoff `2^(-100/n)` below which the
    /// power is taken as zero; the power is then taken by squaring (see [`whole_power`]).
    pub(crate) whole: Option<(u32, f32)>,
}

/// `x^n` by squaring (`n >= 1`), for `x` in `[cutoff, 1]` where `x^n >= 2^-100`: every
/// product stays normal, and the relative error is about `n` ulps (under 4e-6 up to 64).
/// The DVR lanes' `light8` takes the same multiplications in the same order.
#[inline(always)]
pub(crate) fn whole_power(x: f32, mut n: u32) -> f32 {
    let (mut acc, mut base) = (1.0f32, x);
    loop {
        if n & 1 == 1 {
            acc *= base;
        }
        n >>= 1;
        if n == 0 {
            return acc;
        }
        base *= base;
    }
}

/// `x^shininess` at `SPECULAR_ENTRIES + 2` points of `[0, 1]` (the last repeats 1).
fn specular_table(shininess: f32) -> Vec<f32> {
    let n = SPECULAR_ENTRIES;
    (0..=n + 1)
        .map(|k| {
            let p = (k.min(n) as f64 / n as f64).powf(shininess as f64);
            // Powers this small (below 8e-31) are taken as zero: otherwise the low
            // entries of a high shininess are subnormal, and every lit sample whose
            // normal is far from the halfway vector pays a microcode assist on them;
            // they add nothing visible.
            if p < SPECULAR_FLOOR {
                0.0
            } else {
                p as f32
            }
        })
        .collect()
}

impl Lights {
    /// For a camera looking along `forward`.
    pub(crate) fn new(lighting: &Lighting, forward: DVec3) -> Self {
        let view = -forward;
        let light = lighting
            .direction
            .map_or(view, |d| DVec3::from_array(d).normalize());
        // A headlight's halfway vector is the view itself (exactly, not the rounding of
        // normalising twice the view), which lets the vector kernel take one dot for all.
        let half = if lighting.direction.is_none() {
            view
        } else {
            (view + light).normalize_or(view)
        };
        let whole = (lighting.shininess.fract() == 0.0
            && (1.0..=64.0).contains(&lighting.shininess))
        .then(|| {
            let n = lighting.shininess as u32;
            // Rounded up, so that x >= cutoff keeps x^n >= 2^-100 (within rounding).
            let cut = 2f64.powf(-100.0 / n as f64) as f32;
            (n, cut.next_up())
        });
        let specular = match whole {
            Some(_) => Vec::new(),
            None => specular_table(lighting.shininess),
        };
        Lights {
            lighting: *lighting,
            view: view.as_vec3(),
            light: light.as_vec3(),
            half: half.as_vec3(),
            specular,
            whole,
        }
    }

    /// `x^shininess` for `x` in `[0, 1]`: squared (see [`whole_power`]), or linear between
    /// table entries (error under 2e-4 for shininess from 1 to 128).
    #[inline(always)]
    fn power(&self, x: f32) -> f32 {
        if let Some((n, cut)) = self.whole {
            return if x >= cut {
                whole_power(x.min(1.0), n)
            } else {
                0.0
            };
        }
        let f = x.clamp(0.0, 1.0) * SPECULAR_ENTRIES as f32;
        let i = f as usize;
        let t = f - i as f32;
        self.specular[i] + (self.specular[i + 1] - self.specular[i]) * t
    }

    /// The ambient-plus-diffuse factor and the specular term for unit normal `n` (zero for a
    /// zero normal: ambient only).
    #[inline(always)]
    pub(crate) fn terms(&self, n: Vec3) -> (f32, f32) {
        let l = &self.lighting;
        if n == Vec3::ZERO {
            return (l.ambient, 0.0);
        }
        let n = if n.dot(self.view) < 0.0 { -n } else { n };
        let ndl = n.dot(self.light).max(0.0);
        let spec = if ndl > 0.0 {
            self.power(n.dot(self.half).max(0.0))
        } else {
            0.0
        };
        (l.ambient + l.diffuse * ndl, l.specular * spec)
    }

    /// Lit straight colour `c` (each channel at most 1).
    #[inline(always)]
    pub(crate) fn color(&self, c: [f32; 3], n: Vec3) -> [f32; 3] {
        let (k, s) = self.terms(n);
        c.map(|x| (x * k + s).min(1.0))
    }

    /// Lit premultiplied colour `c` (each channel at most its alpha).
    #[inline(always)]
    pub(crate) fn premultiplied(&self, c: [f32; 4], n: Vec3) -> [f32; 4] {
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
    fn the_specular_table_matches_the_power() {
        // Fractional or above 64: tabled (whole ones up to 64 are squared).
        for shininess in [1.5f32, 7.5, 40.5, 128.0] {
            let l = Lights::new(
                &Lighting {
                    shininess,
                    ..Default::default()
                },
                DVec3::Z,
            );
            for k in 0..=5000 {
                let x = k as f32 / 5000.0;
                assert!(
                    (l.power(x) - x.powf(shininess)).abs() < 2e-4,
                    "{shininess} {x}"
                );
            }
        }
    }

    #[test]
    fn the_specular_table_holds_no_subnormals() {
        for shininess in [0.5f32, 40.5, 128.0, 1000.0] {
            let l = Lights::new(
                &Lighting {
                    shininess,
                    ..Default::default()
                },
                DVec3::Z,
            );
            assert_eq!(l.specular.len(), SPECULAR_ENTRIES + 2);
            assert!(
                l.specular.iter().all(|&p| p == 0.0 || p.is_normal()),
                "{shininess}"
            );
            // Lerps between entries and the specular weight keep them normal.
            for k in 0..=50_000 {
                let p = l.power(k as f32 / 50_000.0) * 0.01;
                assert!(p == 0.0 || p.is_normal(), "{shininess}: {p:e}");
            }
        }
        assert_eq!(SPECULAR_FLOOR, 2f64.powi(-100));
    }

    #[test]
    fn whole_shininess_is_squared_within_a_few_ulps() {
        for n in 1..=64u32 {
            let l = Lights::new(
                &Lighting {
                    shininess: n as f32,
                    ..Default::default()
                },
                DVec3::Z,
            );
            assert_eq!(l.whole.map(|w| w.0), Some(n));
            let mut worst = 0f64;
            for k in 0..=20_000 {
                let x = k as f32 / 20_000.0;
                let want = (x as f64).powi(n as i32);
                let got = l.power(x) as f64;
                // Relative where the power reaches 1e-4; below the cutoff it is zero.
                worst = worst.max((got - want).abs() / want.max(1e-4));
                assert!(got == 0.0 || got >= 7e-31, "{n} {x}: {got:e}");
            }
            assert!(worst < 4e-6, "shininess {n}: {worst:e}");
        }
        for s in [0.5f32, 40.5, 65.0] {
            let l = Lights::new(
                &Lighting {
                    shininess: s,
                    ..Default::default()
                },
                DVec3::Z,
            );
            assert!(l.whole.is_none(), "{s} is tabled");
        }
    }

    #[test]
    fn headlight_is_two_sided_and_a_side_light_darkens_a_facing_normal() {
        let head = Lights::new(&Lighting::default(), DVec3::Z);
        let (front, s) = head.terms(-Vec3::Z);
        let (back, _) = head.terms(Vec3::Z);
        assert!((front - 0.9).abs() < 1e-6 && (back - 0.9).abs() < 1e-6 && (s - 0.3).abs() < 1e-6);
        let side = Lights::new(
            &Lighting {
                direction: Some([1.0, 0.0, 0.0]),
                ..Default::default()
            },
            DVec3::Z,
        );
        let (k, _) = side.terms(-Vec3::Z);
        assert!((k - 0.2).abs() < 1e-6, "only ambient: {k}");
        let (k, _) = side.terms(Vec3::X);
        assert!((k - 0.9).abs() < 1e-6);
    }
}
