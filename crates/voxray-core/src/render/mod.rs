//! Ray-cast rendering: settings, the entry points, and the images they return.
//!
//! One render is one plan carried out by one driver, and one sample's path reads top to
//! bottom:
//!
//! ```text
//! plan::Choices::decide    step, kept structures, kernels, traversal       (plan)
//! driver::drive            tiles on the rayon pool, footprints to skip work (driver)
//! span::Setup::span        pixel -> camera ray -> index space, clipped      (span)
//! traversal::Blocks        the skipping blocks a ray crosses, in order      (traversal)
//! integrate::*             per mode family: line, extreme, dvr, iso          (integrate)
//! composite::Partial       a brick's partial image, combined, finished      (composite)
//! ```

pub mod composite;
pub(crate) mod driver;
pub(crate) mod integrate;
pub mod layers;
pub mod lighting;
pub mod look;
pub mod plan;
pub(crate) mod span;
pub mod transfer;
pub(crate) mod traversal;

use crate::camera::{Camera, ResolvedCamera};
use crate::cancel::Cancel;
use crate::clip::Clipping;
use crate::error::{ensure_param, Error, Result};
use crate::exec::Exec;
use crate::sampling::Interpolation;
use crate::volume::{AnyVolume, Voxel};
use crate::with_volume;

pub use composite::{Brick, GlobalGrid, Partial};
pub use look::{Classify, Dvr, Look, RgbaImage};

/// Tile side in pixels.
pub(crate) const TILE: usize = 16;

/// The default of [`RenderSettings::max_samples`]: some minutes of a two-core machine at most.
pub const DEFAULT_MAX_SAMPLES: f64 = 2.0e11;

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
    /// How the render runs: kernels, fast paths, threads ([`Exec`]); never the picture.
    pub exec: Exec,
    /// Most samples the render may take (pixels times the samples of a ray through the
    /// volume's diagonal, estimated before any is taken); more is an [`Error::Limit`].
    pub max_samples: f64,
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
            exec: Exec::default(),
            max_samples: DEFAULT_MAX_SAMPLES,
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
        self.exec.validate()?;
        ensure_param!(
            self.max_samples > 0.0,
            "max_samples",
            "must be positive, got {}",
            self.max_samples
        );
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

/// Render the projection `settings.mode` of `volume` seen by `camera`: the one-brick case of
/// [`render_brick`] and [`Partial::finish`].
pub fn render(volume: &AnyVolume<'_>, camera: &Camera, settings: &RenderSettings) -> Result<Image> {
    render_cancellable(volume, camera, settings, None)
}

/// [`render`], stopping with [`Error::Cancelled`] once `cancel` is set.
pub fn render_cancellable(
    volume: &AnyVolume<'_>,
    camera: &Camera,
    settings: &RenderSettings,
    cancel: Option<&Cancel>,
) -> Result<Image> {
    settings.validate()?;
    let global = GlobalGrid {
        dims: volume.dims(),
        geometry: *volume.geometry(),
    };
    let rc = camera.resolve(&global.geometry.box_corners(global.dims))?;
    let partial = with_volume!(volume, v => plan::project(
        &Brick::whole(v.grid), &global, &rc, settings, v.prepared, cancel
    ))?;
    Ok(partial.finish(settings.background))
}

/// Render one brick of the volume described by `global` under the global camera.
pub fn render_brick<T: Voxel>(
    brick: &Brick<'_, T>,
    global: &GlobalGrid,
    camera: &Camera,
    settings: &RenderSettings,
) -> Result<Partial> {
    settings.validate()?;
    brick.validate(global)?;
    let rc = camera.resolve(&global.geometry.box_corners(global.dims))?;
    plan::project(brick, global, &rc, settings, None, None)
}

/// Render `volume` in colour.
pub fn render_rgba(
    volume: &AnyVolume<'_>,
    camera: &Camera,
    settings: &RenderSettings,
    look: &Look,
) -> Result<RgbaImage> {
    render_rgba_until(volume, camera, settings, look, None)
}

/// Render `volume` in colour, each ray stopping at the ray parameter `far[pixel]` (NaN: no
/// limit): the volume in front of geometry drawn at those depths (see
/// [`crate::render::composite::overlay`]).
pub fn render_rgba_until(
    volume: &AnyVolume<'_>,
    camera: &Camera,
    settings: &RenderSettings,
    look: &Look,
    far: Option<&[f32]>,
) -> Result<RgbaImage> {
    render_rgba_cancellable(volume, camera, settings, look, far, None)
}

/// [`render_rgba_until`], stopping with [`Error::Cancelled`] once `cancel` is set.
pub fn render_rgba_cancellable(
    volume: &AnyVolume<'_>,
    camera: &Camera,
    settings: &RenderSettings,
    look: &Look,
    far: Option<&[f32]>,
    cancel: Option<&Cancel>,
) -> Result<RgbaImage> {
    settings.validate()?;
    let dims = volume.dims();
    let geometry = *volume.geometry();
    let global = GlobalGrid { dims, geometry };
    let rc = camera.resolve(&geometry.box_corners(dims))?;
    with_volume!(volume, v => plan::shade(
        &Brick::whole(v.grid), &global, &rc, settings, look, far, v.prepared, cancel
    ))
}

/// Ghost voxels a colour brick needs around what it owns (central differences of the
/// trilinear field read two voxels out).
pub const COLOR_GHOST: usize = 2;

/// Render one brick of the volume described by `global` in colour, under the global camera:
/// the premultiplied composite of the samples the brick owns, to be laid over the partial
/// images of the bricks behind it ([`RgbaImage::over`]) in visibility order.
///
/// Early termination is off inside a brick (it would depend on what lies in front), and the
/// step may be at most one voxel, so that the sample before a brick's first lies in its ghost
/// layer (iso bisection and pre-integration read it).
pub fn render_rgba_brick<T: Voxel>(
    brick: &Brick<'_, T>,
    global: &GlobalGrid,
    camera: &Camera,
    settings: &RenderSettings,
    look: &Look,
) -> Result<RgbaImage> {
    settings.validate()?;
    look::validate_look(look)?;
    brick.validate_ghost(global, COLOR_GHOST)?;
    let step = settings.resolve_step(global)?;
    ensure_param!(
        step <= global.geometry.min_spacing() * (1.0 + 1e-9),
        "step",
        "of a bricked colour render must be at most one voxel ({}), got {step}",
        global.geometry.min_spacing()
    );
    let rc = camera.resolve(&global.geometry.box_corners(global.dims))?;
    let look = match look {
        Look::Dvr(d) => Look::Dvr(Dvr {
            early_stop: 1.0,
            ..d.clone()
        }),
        other => other.clone(),
    };
    plan::shade(brick, global, &rc, settings, &look, None, None, None)
}
