//! Ray-cast rendering: settings, the one entry point, and the image it returns.
//!
//! One sample's path reads top to bottom: pixel -> camera ray ([`crate::camera`]) -> the ray in
//! index space clipped to the box ([`crate::ray`]) -> integration along the ray
//! ([`projection`]) -> the partial image of a brick ([`brick`]) -> the final image. Tiles and
//! threads live in [`tiles`] only; under parallel rays, `footprint` takes MIP and MinIP brick
//! by brick instead, and finds where DVR rays first meet a visible brick.
//!
//! Samples lie at `t_k = (k + s) * step` for whole `k`, measured from the ray's start, where
//! `s = 0.5` or a per-pixel seeded jitter in `[0, 1)`. Anchoring samples to the ray, not to the
//! box entry, is what lets any brick of a volume take exactly the samples the whole volume
//! would.

pub mod brick;
pub(crate) mod footprint;
pub mod lighting;
pub mod overlay;
pub mod projection;
pub mod shaded;
pub mod tiles;
pub mod transfer;
#[cfg(target_arch = "x86_64")]
pub(crate) mod vector;

use crate::camera::{Camera, ResolvedCamera};
use crate::clip::Clipping;
use crate::error::{ensure_param, Error, Result};
use crate::sampling::Interpolation;
use crate::volume::AnyVolume;
use crate::with_volume;

pub use brick::{Brick, GlobalGrid, Partial};

/// Most samples a single ray may take; a smaller step is refused, not run for hours.
pub const MAX_SAMPLES_PER_RAY: f64 = 4.0e6;

/// What a ray computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Line integral of the field, `sum f * step`, in value x world units.
    Xray,
    /// Maximum intensity projection.
    Mip,
    /// Minimum intensity projection.
    Minip,
    /// Mean value along the chord inside the volume (the line integral over the chord length).
    Average,
}

impl Mode {
    /// Every mode's name, as the public API spells it.
    pub const NAMES: [&'static str; 4] = ["xray", "mip", "minip", "average"];

    /// Parse a mode name; the error lists the allowed names.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "xray" => Ok(Mode::Xray),
            "mip" => Ok(Mode::Mip),
            "minip" => Ok(Mode::Minip),
            "average" => Ok(Mode::Average),
            other => Err(Error::Parameter {
                name: "mode",
                message: format!("must be one of {}, got {other:?}", Self::NAMES.join(", ")),
            }),
        }
    }
}

/// Everything besides the volume and the camera that decides the picture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderSettings {
    /// What each ray computes.
    pub mode: Mode,
    /// How the field is read between centres.
    pub interpolation: Interpolation,
    /// Sample distance in world units; `None` is half the smallest spacing.
    pub step: Option<f64>,
    /// Seed of the per-pixel jitter of sample positions; `None` samples at `(k + 0.5) * step`.
    pub jitter_seed: Option<u64>,
    /// Value of pixels whose ray misses the volume.
    pub background: f32,
    /// Also return the depth of the extreme value (MIP and MinIP).
    pub depth: bool,
    /// Skip bricks that cannot change the result and stop rays that cannot change any more.
    /// The picture is the same either way; off is for tests and measurements.
    pub skipping: bool,
    /// Worker threads; `None` uses rayon's global pool (all cores).
    pub threads: Option<usize>,
    /// The crop box and clip planes (world coordinates).
    pub clipping: Clipping,
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            mode: Mode::Mip,
            interpolation: Interpolation::Trilinear,
            step: None,
            jitter_seed: None,
            background: 0.0,
            depth: false,
            skipping: true,
            threads: None,
            clipping: Clipping::default(),
        }
    }
}

impl RenderSettings {
    /// The step in world units for `global`, validated.
    pub fn resolve_step(&self, global: &GlobalGrid) -> Result<f64> {
        let step = self.step.unwrap_or(0.5 * global.geometry.min_spacing());
        ensure_param!(
            step.is_finite() && step > 0.0,
            "step",
            "must be finite and positive, got {step}"
        );
        let corners = global.geometry.box_corners(global.dims);
        let diag = (corners[0] - corners[7]).length();
        ensure_param!(
            diag / step <= MAX_SAMPLES_PER_RAY,
            "step",
            "{step} would take {:.0} samples along the volume's diagonal (limit {MAX_SAMPLES_PER_RAY:.0})",
            diag / step
        );
        Ok(step)
    }

    /// Check every field; the error names the parameter.
    pub fn validate(&self) -> Result<()> {
        self.clipping.validate()?;
        ensure_param!(
            self.background.is_finite(),
            "background",
            "must be finite, got {}",
            self.background
        );
        if let Some(t) = self.threads {
            ensure_param!(
                (1..=1024).contains(&t),
                "threads",
                "must be between 1 and 1024, got {t}"
            );
        }
        if self.depth {
            ensure_param!(
                matches!(self.mode, Mode::Mip | Mode::Minip),
                "depth",
                "is only defined for mip and minip"
            );
        }
        Ok(())
    }
}

/// A rendered float image, row 0 at the top.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Pixels across.
    pub width: usize,
    /// Pixels down.
    pub height: usize,
    /// `height * width` values, row-major.
    pub values: Vec<f32>,
    /// With [`RenderSettings::depth`]: distance from the ray's start to the first sample
    /// holding the extreme value, NaN where the ray misses.
    pub depth: Option<Vec<f32>>,
    /// Per pixel, whether the ray met the volume.
    pub hit: Vec<bool>,
    /// The camera the image was rendered with.
    pub camera: ResolvedCamera,
    /// The sample distance used.
    pub step: f64,
}

/// Render `volume` seen by `camera`: the one-brick case of [`render_brick`] and
/// [`Partial::finish`].
pub fn render(volume: &AnyVolume<'_>, camera: &Camera, settings: &RenderSettings) -> Result<Image> {
    let global = GlobalGrid {
        dims: volume.dims(),
        geometry: *volume.geometry(),
    };
    let partial = with_volume!(volume, v => render_part(
        &Brick::whole(v.grid), &global, camera, settings, v.prepared
    ))?;
    Ok(partial.finish(settings.background))
}

/// Render one brick of the volume described by `global` under the global camera.
pub fn render_brick<T: crate::Voxel>(
    brick: &Brick<'_, T>,
    global: &GlobalGrid,
    camera: &Camera,
    settings: &RenderSettings,
) -> Result<Partial> {
    render_part(brick, global, camera, settings, None)
}

/// [`render_brick`], the skipping bricks taken from `prepared` when given (the brick is then
/// the whole volume).
fn render_part<T: crate::Voxel>(
    brick: &Brick<'_, T>,
    global: &GlobalGrid,
    camera: &Camera,
    settings: &RenderSettings,
    prepared: Option<&crate::Prepared>,
) -> Result<Partial> {
    settings.validate()?;
    brick.validate(global)?;
    let step = settings.resolve_step(global)?;
    let resolved = camera.resolve(&global.geometry.box_corners(global.dims))?;
    tiles::render_tiles(brick, global, &resolved, settings, step, prepared)
}
