//! What a colour render draws: direct volume rendering through a transfer function, or the
//! ray-cast isosurface, and the premultiplied RGBA image either gives.

use crate::camera::ResolvedCamera;
use crate::error::{ensure_param, Result};
use crate::render::lighting::Lighting;
use crate::render::transfer::{Curve, TransferFunction, TransferFunction2D};

/// How DVR classifies a sample.
#[derive(Debug, Clone, PartialEq)]
pub enum Classify {
    /// By value.
    Value(TransferFunction),
    /// By value and gradient magnitude.
    ValueGradient(TransferFunction2D),
}

/// Direct volume rendering settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Dvr {
    /// Colour and opacity per sample.
    pub classify: Classify,
    /// Opacity times this factor of the gradient magnitude (value units per world unit).
    pub gradient_opacity: Option<Curve>,
    /// World length the transfer function's opacities are given for.
    pub reference_step: f64,
    /// Rays stop at this opacity.
    pub early_stop: f32,
    /// Shade samples by the gradient.
    pub lighting: Option<Lighting>,
    /// Integrate back to front instead (same picture; for tests).
    pub back_to_front: bool,
    /// Composite pre-integrated segments between samples (1D transfer functions only).
    pub preintegrated: bool,
}

impl Dvr {
    /// Plain DVR of a 1D transfer function: no shading, early stop at 0.99.
    pub fn new(tf: TransferFunction, reference_step: f64) -> Self {
        Dvr {
            classify: Classify::Value(tf),
            gradient_opacity: None,
            reference_step,
            early_stop: 0.99,
            lighting: None,
            back_to_front: false,
            preintegrated: false,
        }
    }

    pub(crate) fn validate(&self) -> Result<()> {
        ensure_param!(
            self.reference_step.is_finite() && self.reference_step > 0.0,
            "reference_step",
            "must be positive"
        );
        ensure_param!(
            (0.0..=1.0).contains(&self.early_stop),
            "early_stop",
            "must be in [0, 1], got {}",
            self.early_stop
        );
        if let Some(l) = &self.lighting {
            l.validate()?;
        }
        if self.preintegrated {
            ensure_param!(
                matches!(self.classify, Classify::Value(_)),
                "preintegrated",
                "needs a 1D transfer function"
            );
            ensure_param!(
                !self.back_to_front,
                "preintegrated",
                "has no back-to-front path"
            );
        }
        Ok(())
    }

    pub(crate) fn needs_gradient(&self) -> bool {
        self.lighting.is_some()
            || self.gradient_opacity.is_some()
            || matches!(self.classify, Classify::ValueGradient(_))
    }
}

/// What a colour render draws.
#[derive(Debug, Clone, PartialEq)]
pub enum Look {
    /// Direct volume rendering.
    Dvr(Dvr),
    /// The first crossing of `level`, shaded.
    Iso {
        /// The level.
        level: f32,
        /// Surface colour.
        color: [f32; 3],
        /// Lighting.
        lighting: Lighting,
    },
}

/// A colour render: premultiplied RGBA and the ray parameter of the first surface (iso) or of
/// the point where the opacity first passed one half (DVR), NaN where there is none.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbaImage {
    /// `height * width * 4`.
    pub rgba: Vec<f32>,
    /// `height * width`.
    pub depth: Vec<f32>,
    /// The camera used.
    pub camera: ResolvedCamera,
}

/// Check every field of `look`; the error names the parameter.
pub(crate) fn validate_look(look: &Look) -> Result<()> {
    match look {
        Look::Dvr(dvr) => dvr.validate(),
        Look::Iso {
            level, lighting, ..
        } => {
            ensure_param!(level.is_finite(), "level", "must be finite, got {level}");
            lighting.validate()
        }
    }
}
