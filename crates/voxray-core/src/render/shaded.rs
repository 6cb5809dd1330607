//! The colour modes: direct volume rendering through a transfer function (`dvr`) and the
//! ray-cast isosurface (`iso`), both to premultiplied RGBA.
//!
//! DVR is emission-absorption, front to back: each sample's opacity from the transfer function
//! is given per `reference_step` of world length and corrected for the length the sample
//! stands for, `1 - (1 - a)^(w / reference_step)`, so halving the step leaves the picture the
//! same apart from sampling error; the end samples stand for the pieces up to the box faces
//! (or clip surfaces), so a uniform slab of length L lets `(1 - a)^(L / reference_step)`
//! through, exactly. Rays stop once their opacity reaches `early_stop`. A back-to-front
//! integrator gives the same picture (tests compare them).
//!
//! Pre-integrated DVR composites segments between consecutive samples instead, from a table
//! of whole segments ([`PreIntegrated`]); the pieces from the box faces to the first and last
//! sample are constant-value pieces.
//!
//! With skipping on, DVR steps over bricks whose value range the transfer function maps to
//! zero opacity (a constant-time range-maximum over the lookup table); those samples would add
//! exactly nothing, so the picture is the same up to the rounding of the eight-sample chunks'
//! sums, which group the samples by the runs of visible bricks. Iso steps over bricks whose
//! largest value is below the level.
//!
//! Iso finds the first sample at or above the level, refines the crossing by bisection of the
//! trilinear field, and shades it, the normal from the field's gradient (central differences,
//! in world units).

use std::cell::Cell;
use std::ops::ControlFlow;

use glam::{DMat3, DVec3, Mat3, Vec3};
use rayon::prelude::*;

use crate::camera::{Camera, ResolvedCamera};
use crate::error::{ensure_param, Result};
use crate::minmax::MinMaxGrid;
use crate::prepared::{BrickLevels, Prepared, PAD};
use crate::render::footprint::{Footprints, Layout};
use crate::render::lighting::{Lighting, Lights};
use crate::render::projection::{BrickRef, Context, Level, Span};
use crate::render::tiles::{object_order, sample_offset, Setup, TILE};
use crate::render::transfer::{
    AlphaRange, Curve, PreIntegrated, StepTable, TransferFunction, TransferFunction2D,
};
#[cfg(target_arch = "x86_64")]
use crate::render::vector;
use crate::render::RenderSettings;
use crate::render::{Brick, GlobalGrid};
#[cfg(target_arch = "x86_64")]
use crate::sampling::avx2;
use crate::sampling::{Interpolation, Sampler};
use crate::volume::{AnyVolume, Voxel, VoxelKind};
use crate::with_volume;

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

    fn validate(&self) -> Result<()> {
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

    fn needs_gradient(&self) -> bool {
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
/// [`crate::render::overlay`]).
pub fn render_rgba_until(
    volume: &AnyVolume<'_>,
    camera: &Camera,
    settings: &RenderSettings,
    look: &Look,
    far: Option<&[f32]>,
) -> Result<RgbaImage> {
    settings.validate()?;
    validate_look(look)?;
    let dims = volume.dims();
    let geometry = *volume.geometry();
    let global = GlobalGrid { dims, geometry };
    let step = settings.resolve_step(&global)?;
    let rc = camera.resolve(&geometry.box_corners(dims))?;
    if let Some(far) = far {
        ensure_param!(
            far.len() == rc.width * rc.height,
            "depth",
            "has {} values for a {}x{} image",
            far.len(),
            rc.width,
            rc.height
        );
    }
    let run = || {
        with_volume!(volume, v => shade_brick(
            &Brick::whole(v.grid), &global, &rc, settings, look, step, far, v.prepared
        ))
    };
    crate::threads::with_threads(settings.threads, run)?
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
    validate_look(look)?;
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
    let run = || shade_brick(brick, global, &rc, settings, &look, step, None, None);
    crate::threads::with_threads(settings.threads, run)?
}

fn validate_look(look: &Look) -> Result<()> {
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

/// Per render: reading the field and its gradient.
struct Field<'s, 'a, T> {
    sampler: &'s Sampler<'a, T>,
    interpolation: Interpolation,
    /// Index-space differences to a world gradient.
    to_world: Mat3,
}

impl<T: Voxel> Field<'_, '_, T> {
    #[inline]
    fn value(&self, p: [f32; 3]) -> f32 {
        self.sampler.sample(p, self.interpolation)
    }

    /// The world gradient at index position `p` (central differences of the trilinear field).
    #[inline]
    fn gradient(&self, p: [f32; 3]) -> Vec3 {
        self.to_world * Vec3::from_array(self.sampler.central_difference(p))
    }
}

/// One ray's colour and depth, from its span.
/// One ray's colour and depth, from its span and whether the span starts in a visible
/// brick (its first hit, see `footprint`).
type RayShader<'a> = Box<dyn Fn(&Span, bool) -> ([f32; 4], f32) + Sync + 'a>;

/// The shading normal from a gradient: toward lower values, unit length (zero if flat).
#[inline]
fn normal(g: Vec3) -> Vec3 {
    (-g).normalize_or_zero()
}

/// Render `brick` in colour; the skipping bricks from `prepared` when given (it must be the
/// brick's, which is then the whole volume).
#[allow(clippy::too_many_arguments)]
fn shade_brick<T: Voxel>(
    brick: &Brick<'_, T>,
    global: &GlobalGrid,
    rc: &ResolvedCamera,
    settings: &RenderSettings,
    look: &Look,
    step: f64,
    far: Option<&[f32]>,
    prepared: Option<&Prepared>,
) -> Result<RgbaImage> {
    let geometry = &global.geometry;
    let grid = &brick.grid;
    let setup = Setup::for_brick(global, brick.lo, brick.hi, step, &settings.clipping, rc);
    let sampler = Sampler::with_offset(grid, brick.offset);
    // DVR of a u8 volume reads its padded copy (see `prepared::Padded`): no chunk near a
    // face takes the clamped kernels. The walk and the footprints keep the grid's sampler.
    let padded = match (prepared, look, T::KIND) {
        (Some(p), Look::Dvr(_), VoxelKind::U8) if brick.offset == [0; 3] && padded_copies() => {
            p.padded(grid)?
        }
        _ => None,
    };
    let padded_sampler = padded.as_ref().map(|g| Sampler::padded(g, PAD));
    let field = Field {
        sampler: padded_sampler.as_ref().unwrap_or(&sampler),
        interpolation: settings.interpolation,
        to_world: (DMat3::from_cols_array_2d(&geometry.direction)
            * DMat3::from_diagonal(DVec3::from_array(geometry.spacing).recip()))
        .as_mat3(),
    };
    let want_grids = settings.skipping
        && match look {
            Look::Dvr(d) => !d.back_to_front,
            Look::Iso { .. } => true,
        };
    let built;
    let grids = match (want_grids, prepared) {
        (false, _) => None,
        (true, Some(p)) => Some(p.bricks(grid)?.pair()),
        (true, None) => {
            built = BrickLevels::build(grid);
            Some(built.pair())
        }
    };
    let ctx = Context::new(&sampler, grids, None, settings);
    let (w, h) = (rc.width, rc.height);
    let (tiles_x, tiles_y) = (w.div_ceil(TILE), h.div_ceil(TILE));
    // Under parallel rays, DVR rays start at their first visible brick (see `footprint`).
    let mut first_hits = None;
    let ray_shader: RayShader<'_> = match look {
        Look::Dvr(dvr) => {
            let pre = match (&dvr.classify, dvr.preintegrated) {
                (Classify::Value(tf), true) => {
                    Some(PreIntegrated::new(tf, dvr.reference_step, step))
                }
                _ => None,
            };
            // A 1D function read sample by sample: compact interpolated tables, the interior
            // samples' (all one step long) with the opacity correction built in.
            let tables = match (&dvr.classify, &dvr.gradient_opacity, &pre) {
                (Classify::Value(tf), None, None) => {
                    let ratio = (step / dvr.reference_step) as f32;
                    Some(Tables {
                        interior: tf.for_step(ratio, dvr.lighting.is_none()),
                        base: tf.for_step(1.0, false),
                    })
                }
                _ => None,
            };
            let alpha = match (&tables, &dvr.classify) {
                (Some(t), _) => t.base.alpha_range(),
                (None, Classify::Value(tf)) => tf.alpha_range(),
                (None, Classify::ValueGradient(tf)) => tf.alpha_range(),
            };
            let visible = grids.map(|grids| Visible::new(grids, &alpha));
            if let (Some(v), Some((fine, _)), false, true) =
                (&visible, grids, rc.perspective, object_order())
            {
                let layout = Layout {
                    mm: fine,
                    offset: brick.offset,
                    global_dims: global.dims,
                    geometry,
                    tile: TILE,
                    tiles: [tiles_x, tiles_y],
                };
                first_hits = Some(Footprints::visible(&layout, rc, |id| v.fine[id]));
            }
            let ray = DvrRay {
                dvr,
                field: &field,
                lights: dvr.lighting.map(|l| Lights::new(&l, rc.forward)),
                pre,
                tables,
                vector: field.sampler.vector_kernels(settings.interpolation),
                stop: Stopping::new(
                    alpha.peak(),
                    (step / dvr.reference_step) as f32,
                    dvr.early_stop,
                ),
            };
            Box::new(move |span: &Span, hit: bool| match (grids, &visible) {
                (Some(grids), Some(visible)) => ray.skipping(&ctx, grids, visible, span, hit),
                _ => ray.plain(span),
            })
        }
        Look::Iso {
            level,
            color,
            lighting,
        } => {
            let lights = Lights::new(lighting, rc.forward);
            let (field, ctx) = (&field, &ctx);
            Box::new(move |span: &Span, _| {
                iso_ray(field, ctx, grids, span, *level, *color, &lights)
            })
        }
    };
    // Cleared band by band in the parallel loops below, not here: a serial pass over the
    // image was a few per cent of a two-thread render.
    let mut rgba: Vec<f32> = Vec::with_capacity(w * h * 4);
    let mut depth: Vec<f32> = Vec::with_capacity(w * h);
    let (rgba_out, depth_out) = (
        &mut rgba.spare_capacity_mut()[..w * h * 4],
        &mut depth.spare_capacity_mut()[..w * h],
    );
    let t_max = |row: usize, col: usize| {
        far.map_or(f64::INFINITY, |f| {
            let t = f[row * w + col];
            if t.is_nan() {
                f64::INFINITY
            } else {
                t as f64
            }
        })
    };
    if let Some(fp) = &first_hits {
        // A band of tile rows per task, each tile's pixels written in place, the heaviest
        // bands first: the work sits in the bands the volume's middle projects to (one band
        // was an eighth of a worker's share), and a heavy band taken last leaves the other
        // worker idle. One task per band, as marching cubes has one per slab, so that a
        // worker that runs dry steals a band, not half the image. (A queue that every worker
        // of the pool pulled from, by `rayon::broadcast`, rendered no faster and made a
        // render wait for every worker of the pool, busy or not: the viewer's frames,
        // rendered while others were, took two to three times as long to reach the page.)
        let mut bands: Vec<_> = rgba_out
            .chunks_mut(w * TILE * 4)
            .zip(depth_out.chunks_mut(w * TILE))
            .enumerate()
            .collect();
        let weight = |ty: usize| {
            (0..tiles_x)
                .map(|tx| fp.weight(ty * tiles_x + tx))
                .sum::<usize>()
        };
        // Heaviest first; ties by band, for a fixed order.
        bands.sort_by_key(|(ty, _)| (std::cmp::Reverse(weight(*ty)), *ty));
        bands
            .into_par_iter()
            .with_max_len(1)
            .for_each(|(ty, (band, dband))| {
                let (band, dband) = (filled(band, 0.0), filled(dband, f32::NAN));
                let r0 = ty * TILE;
                let mut spans = Vec::with_capacity(TILE * TILE);
                for tx in 0..tiles_x {
                    let t = ty * tiles_x + tx;
                    // No visible brick's footprint meets the tile: every ray misses.
                    if fp.misses(t) {
                        continue;
                    }
                    let c0 = tx * TILE;
                    let cols = (c0 + TILE).min(w) - c0;
                    spans.clear();
                    for row in r0..(r0 + TILE).min(h) {
                        for col in c0..c0 + cols {
                            let s = sample_offset(settings.jitter_seed, row * w + col);
                            let hit = setup.span(rc, row, col, s, t_max(row, col));
                            spans.push(hit.map(|(span, _)| span));
                        }
                    }
                    let first = fp.first_hits(t, (r0, c0), cols, &spans, sampler.offset());
                    for (i, (span, first)) in spans.iter().zip(first).enumerate() {
                        // Samples before the first hit lie in bricks the transfer function
                        // leaves transparent: the walk would skip them anyway.
                        let Some(span) = span.filter(|s| first < s.j1) else {
                            continue;
                        };
                        let (px, d) = ray_shader(
                            &Span {
                                j0: first.max(span.j0),
                                ..span
                            },
                            true,
                        );
                        let at = (i / cols) * w + c0 + i % cols;
                        band[at * 4..at * 4 + 4].copy_from_slice(&px);
                        dband[at] = d;
                    }
                }
            });
    } else {
        rgba_out
            .par_chunks_mut(w * 4)
            .zip(depth_out.par_chunks_mut(w))
            .enumerate()
            .for_each(|(row, (line, dline))| {
                let (line, dline) = (filled(line, 0.0), filled(dline, f32::NAN));
                for col in 0..w {
                    let s = sample_offset(settings.jitter_seed, row * w + col);
                    let Some((span, _)) = setup.span(rc, row, col, s, t_max(row, col)) else {
                        continue;
                    };
                    let (px, d) = ray_shader(&span, false);
                    line[col * 4..col * 4 + 4].copy_from_slice(&px);
                    dline[col] = d;
                }
            });
    }
    // SAFETY: the loops above cut the first `w h 4` (`w h`) slots of the spare capacity into
    // bands (rows) and fill each whole before anything else (`filled`); a panic in them
    // propagates before this point, leaving both vectors empty.
    unsafe {
        rgba.set_len(w * h * 4);
        depth.set_len(w * h);
    }
    Ok(RgbaImage {
        rgba,
        depth,
        camera: *rc,
    })
}

/// Whether DVR of a kept `u8` volume reads its padded copy: yes unless `VOXRAY_PADDED=0`
/// (read once), for comparing the two paths.
fn padded_copies() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var("VOXRAY_PADDED").map_or(true, |v| v != "0"))
}

/// `slots`, every one set to `v`.
fn filled(slots: &mut [std::mem::MaybeUninit<f32>], v: f32) -> &mut [f32] {
    for x in slots.iter_mut() {
        x.write(v);
    }
    // SAFETY: every element was initialised just now, and `MaybeUninit<f32>` has the layout
    // of `f32`.
    unsafe { &mut *(slots as *mut [std::mem::MaybeUninit<f32>] as *mut [f32]) }
}

/// Per render, which bricks of the two skipping grids the transfer function leaves visible:
/// one table lookup per brick up front instead of a range query at every brick a ray enters.
struct Visible {
    fine: Vec<bool>,
    coarse: Vec<bool>,
}

impl Visible {
    fn new((fine, coarse): (&MinMaxGrid, &MinMaxGrid), alpha: &AlphaRange) -> Self {
        // In parallel: serial, the fine flags were a per cent of an opaque render.
        let flags = |g: &MinMaxGrid| {
            g.ranges
                .par_iter()
                .with_min_len(1024)
                .map(|r| alpha.max_alpha(r.0, r.1) > 0.0)
                .collect()
        };
        Visible {
            fine: flags(fine),
            coarse: flags(coarse),
        }
    }

    #[inline(always)]
    fn get(&self, b: BrickRef) -> bool {
        match b.level {
            Level::Fine => self.fine[b.id],
            Level::Coarse => self.coarse[b.id],
        }
    }
}

/// The running state of one DVR ray, front to back: the premultiplied colour gathered so far
/// and the transmittance `T` (the opacity is `1 - T`). Laying a sample under is then one
/// multiply on the chain from sample to sample (`T *= 1 - a`), where the opacity form
/// (`A += (1 - A) a`) needs a subtract as well; a transparent sample changes nothing.
#[derive(Clone, Copy)]
struct Accum {
    rgb: [f32; 3],
    trans: f32,
    depth: f32,
    /// The next pre-integration piece to composite (pieces are numbered from -1).
    next_piece: i64,
    done: bool,
}

impl Accum {
    /// Premultiplied RGBA and depth.
    fn pixel(&self) -> ([f32; 4], f32) {
        let [r, g, b] = self.rgb;
        ([r, g, b, 1.0 - self.trans], self.depth)
    }
}

/// One DVR ray's integrator.
struct DvrRay<'r, 's, 'a, T> {
    dvr: &'r Dvr,
    field: &'r Field<'s, 'a, T>,
    lights: Option<Lights>,
    pre: Option<PreIntegrated>,
    /// 1D functions without gradient opacity or pre-integration.
    tables: Option<Tables>,
    /// Interior samples go through the vector kernels (trilinear, and the CPU has them).
    vector: bool,
    stop: Stopping,
}

/// How soon a DVR ray can reach its stopping opacity: every sample of one step lets at least
/// `1 - a_max` through (opacity correction and gradient opacity only lower a sample's
/// opacity, shading leaves it alone, and a pre-integrated piece is no more opaque than a
/// constant one at the largest opacity).
#[derive(Clone, Copy)]
struct Stopping {
    /// `ln(1 - a_max)` for one step: zero when no sample has opacity, `-inf` when one can be
    /// opaque.
    log_through: f32,
    /// The transmittance at which a ray stops, `1 - early_stop`.
    stop_at: f32,
    /// Above this transmittance a ray surely gets through two chunks (`stop_at / (1 -
    /// a_max)^16`), so its next batch is a whole one: a compare per batch instead of the
    /// horizon, which on the faint function was a few per cent of a render.
    through_batch: f32,
    /// `ln stop_at` and `1 / log_through`: the horizon takes a subtraction and a multiply
    /// where two divisions were 2.5 % of an opaque render (on the chain from chunk to chunk).
    ln_stop: f32,
    per_log: f32,
}

impl Stopping {
    fn new(peak: f32, ratio: f32, early_stop: f32) -> Self {
        let through = (1.0 - peak.clamp(0.0, 1.0)).powf(ratio);
        let (log_through, stop_at) = (through.ln(), 1.0 - early_stop);
        Stopping {
            log_through,
            stop_at,
            through_batch: stop_at * (-log_through * 16.0).exp(),
            ln_stop: stop_at.ln(),
            per_log: 1.0 / log_through,
        }
    }

    /// Whether a ray of transmittance `trans` surely gets through the next sixteen samples.
    #[inline(always)]
    fn batch_through(&self, trans: f32) -> bool {
        trans > self.through_batch
    }

    /// About the number of samples within which a ray of transmittance `trans` does not
    /// stop, the largest `n` with `T (1 - a_max)^n > 1 - early_stop` (off by up to
    /// `0.06 / |ln(1 - a_max)|` from the rough logarithm, and end samples may stand for up to
    /// one and a half steps). Only how the walk hands runs over and how many chunks a batch
    /// gathers depend on it: no sample's colour, only (through the runs' pieces) the grouping
    /// of the chunks' sums, so the picture within float rounding, and never the thread count.
    #[inline]
    fn horizon(&self, trans: f32) -> i64 {
        if self.stop_at <= 0.0 || self.log_through == 0.0 {
            return i64::MAX;
        }
        if trans <= self.stop_at {
            return 0;
        }
        // ln(stop_at / trans) and ln(1 - a_max) are negative (`per_log` is -0 when a sample
        // can be opaque); the cast saturates.
        ((self.ln_stop - rough_ln(trans)) * self.per_log) as i64
    }
}

/// `ln x` for positive normal `x` within 0.06, from the float's bits (the exponent and the
/// mantissa read as a straight line between powers of two): no library call per visit, and
/// the horizon needs no more.
#[inline]
fn rough_ln(x: f32) -> f32 {
    let log2 = x.to_bits() as f32 * (1.0 / (1u32 << 23) as f32) - 127.0;
    log2 * std::f32::consts::LN_2
}

/// Chunks of eight samples whose values (and gradients) are taken before their colours, so
/// that the chunks' gathers overlap (on engine's faint DVR one chunk at a time was a quarter
/// slower than two; six were about 7 % quicker than four, eight no quicker than six). Rays
/// that may stop soon take fewer (see `interior8_sums`).
#[cfg(target_arch = "x86_64")]
const BATCH: usize = 6;

/// Samples a ray that can stop soon takes straight from its first hit (see
/// `DvrRay::skipping`).
const WINDOW: i64 = 48;

/// What the lit stages of a batch leave for the next (see `DvrRay::interior8_sums`): one
/// per thread, never cleared. A batch writes each entry it reads first (the rows of its
/// `chunks` chunks, the colours and gradients of those it marks live), so nothing of an
/// earlier run or ray is read. Clearing it per batch was 2-3 % of a lit render; building it
/// per run (some 4 KB cleared, then moved into place) about as much again.
#[cfg(target_arch = "x86_64")]
struct LitBatch {
    /// Lit chunks deep inside a u8 grid keep the rows their values read, which their central
    /// differences read again.
    deep: [Option<avx2::DeepRows>; BATCH],
    colours: [vector::Rgba8; BATCH],
    grads: [[[f32; avx2::LANES]; 3]; BATCH],
}

#[cfg(target_arch = "x86_64")]
impl LitBatch {
    const EMPTY: Self = LitBatch {
        deep: [const { None }; BATCH],
        colours: [[[0.0; avx2::LANES]; 4]; BATCH],
        grads: [[[0.0; avx2::LANES]; 3]; BATCH],
    };
}

#[cfg(target_arch = "x86_64")]
thread_local! {
    static LIT_BATCH: std::cell::RefCell<LitBatch> = const { std::cell::RefCell::new(LitBatch::EMPTY) };
}

/// The tables of a 1D function for one render.
struct Tables {
    /// Interior samples: opacity corrected for one step, colour premultiplied when unshaded.
    interior: StepTable,
    /// The function itself, for the end samples (whose lengths differ).
    base: StepTable,
}

impl<T: Voxel> DvrRay<'_, '_, '_, T> {
    /// Straight RGBA per reference step at index position `p` of value `v`, and the gradient
    /// when one was needed.
    #[inline(always)]
    fn classify(&self, p: [f32; 3], v: f32) -> ([f32; 4], Vec3) {
        let d = self.dvr;
        let gradient = |c: [f32; 4]| {
            let wanted = c[3] > 0.0 || matches!(d.classify, Classify::ValueGradient(_));
            if wanted && d.needs_gradient() {
                return self.field.gradient(p);
            }
            Vec3::ZERO
        };
        let (mut c, g) = match &d.classify {
            Classify::Value(tf) => {
                let c = tf.lookup(v);
                (c, gradient(c))
            }
            Classify::ValueGradient(tf) => {
                let g = gradient([0.0; 4]);
                (tf.lookup(v, g.length()), g)
            }
        };
        if let Some(curve) = &d.gradient_opacity {
            c[3] *= curve.at(g.length());
        }
        (c, g)
    }

    /// Premultiplied RGBA of sample `j`, its opacity corrected for the length it stands for.
    #[inline(always)]
    fn sample(&self, span: &Span, j: i64) -> [f32; 4] {
        let p = span.pos(j);
        if let Some(tables) = &self.tables {
            let interior = j > 0 && j < span.n - 1;
            let v = self.field.value(p);
            let c = if interior {
                tables.interior.lookup(v)
            } else {
                tables.base.lookup(v)
            };
            if c[3] <= 0.0 {
                return [0.0; 4];
            }
            let (rgb, a) = if interior {
                match &self.lights {
                    None => return c,
                    Some(_) => ([c[0], c[1], c[2]], c[3]),
                }
            } else {
                let ratio = span.weight(j) / self.dvr.reference_step;
                ([c[0], c[1], c[2]], 1.0 - (1.0 - c[3]).powf(ratio as f32))
            };
            let rgb = match &self.lights {
                Some(l) => l.color(rgb, normal(self.field.gradient(p))),
                None => rgb,
            };
            return [rgb[0] * a, rgb[1] * a, rgb[2] * a, a];
        }
        let (c, g) = self.classify(p, self.field.value(p));
        if c[3] <= 0.0 {
            return [0.0; 4];
        }
        let a = 1.0 - (1.0 - c[3]).powf((span.weight(j) / self.dvr.reference_step) as f32);
        let rgb = match &self.lights {
            Some(l) => l.color([c[0], c[1], c[2]], normal(g)),
            None => [c[0], c[1], c[2]],
        };
        [rgb[0] * a, rgb[1] * a, rgb[2] * a, a]
    }

    /// Premultiplied RGBA of pre-integration piece `k`: `[t_in, t_0]` for `k = -1`, `[t_k,
    /// t_k+1]` for `0 <= k < n - 1`, `[t_n-1, t_out]` for `k = n - 1`.
    #[inline]
    fn piece(&self, pre: &PreIntegrated, span: &Span, k: i64) -> [f32; 4] {
        let ends = |k: i64, length: f64| -> [f32; 4] {
            let p = span.pos(k);
            let (c, g) = self.classify(p, self.field.value(p));
            if c[3] <= 0.0 || length <= 0.0 {
                return [0.0; 4];
            }
            let a = 1.0 - (1.0 - c[3]).powf((length / self.dvr.reference_step) as f32);
            let rgb = match &self.lights {
                Some(l) => l.color([c[0], c[1], c[2]], normal(g)),
                None => [c[0], c[1], c[2]],
            };
            [rgb[0] * a, rgb[1] * a, rgb[2] * a, a]
        };
        if k < 0 {
            return ends(0, span.t0 - span.t_in);
        }
        if k >= span.n - 1 {
            return ends(span.n - 1, span.t_out - span.t(span.n - 1));
        }
        let (pf, pb) = (span.pos(k), span.pos(k + 1));
        let mut c = pre.segment(self.field.value(pf), self.field.value(pb));
        if c[3] <= 0.0 {
            return [0.0; 4];
        }
        if self.dvr.needs_gradient() {
            let g = self.field.gradient(pb);
            if let Some(curve) = &self.dvr.gradient_opacity {
                let f = curve.at(g.length());
                c = c.map(|x| x * f);
            }
            if let Some(l) = &self.lights {
                c = l.premultiplied(c, normal(g));
            }
        }
        c
    }

    /// Front to back over samples `[j, end)` (or the pieces they bound).
    #[inline]
    fn composite(&self, span: &Span, j: i64, end: i64, acc: &mut Accum) {
        match (&self.pre, &self.tables) {
            (None, Some(tables)) => self.composite_tabled(tables, span, j, end, acc),
            (None, None) => {
                for j in j..end {
                    if self.add(self.sample(span, j), span.t(j), acc) {
                        return;
                    }
                }
            }
            (Some(pre), _) => {
                // Samples [j, end) bound pieces j - 1 ..= end - 1; piece k is the segment
                // ending at sample k + 1, so a brick takes pieces [j0 - 1, j1 - 1), and the
                // last brick the exit piece n - 1 too.
                let bound = if end == span.j1 && span.j1 < span.n {
                    end - 1
                } else {
                    end
                };
                for k in (j - 1).max(acc.next_piece)..bound {
                    acc.next_piece = k + 1;
                    let t = span.t((k + 1).min(span.n - 1));
                    if self.add(self.piece(pre, span, k), t, acc) {
                        return;
                    }
                }
            }
        }
    }

    /// Lay premultiplied `c` (at ray parameter `t`) under what `acc` holds; true (and `done`
    /// set) once the ray is opaque enough to stop.
    #[inline(always)]
    fn add(&self, c: [f32; 4], t: f64, acc: &mut Accum) -> bool {
        let before = acc.trans;
        for k in 0..3 {
            acc.rgb[k] += before * c[k];
        }
        acc.trans = before * (1.0 - c[3]);
        let alpha = 1.0 - acc.trans;
        if acc.depth.is_nan() && alpha >= 0.5 {
            acc.depth = t as f32;
        }
        acc.done = alpha >= self.dvr.early_stop;
        acc.done
    }

    /// [`Self::composite`] for a 1D function read from its tables: the end samples one by
    /// one, the interior in chunks of eight through the vector kernels where they run.
    fn composite_tabled(&self, tables: &Tables, span: &Span, j: i64, end: i64, acc: &mut Accum) {
        #[cfg(target_arch = "x86_64")]
        if self.vector {
            // The end samples go through the chunks too, their lanes patched (see
            // `end_lanes`): one by one, their gradients (six clamped trilinears each, at the
            // face) and values were a tenth of a shaded render on engine.
            // SAFETY: `vector` is only set where AVX2 is available.
            unsafe { self.interior8(tables, span, j, end, acc) };
            return;
        }
        let mut j = j;
        while j < end {
            if j == 0 || j == span.n - 1 {
                if self.add(self.sample(span, j), span.t(j), acc) {
                    return;
                }
                j += 1;
                continue;
            }
            // Interior samples [j, stop).
            let stop = end.min(span.n - 1);
            for k in j..stop {
                if self.add(self.sample(span, k), span.t(k), acc) {
                    return;
                }
            }
            j = stop;
        }
    }

    /// The central differences of interior samples `j .. j + m` (`m <= 8`, none beyond
    /// `last`), per axis (`d[axis][lane]`), through the vector kernels where they reach.
    #[cfg(target_arch = "x86_64")]
    #[inline]
    fn gradients8(
        &self,
        span: &Span,
        j: i64,
        last: i64,
        m: usize,
        d: &mut [[f32; avx2::LANES]; 3],
    ) {
        let s = self.field.sampler;
        // SAFETY: `vector` is only set where `avx2::available()` and `gatherable()` hold.
        let done = unsafe { s.central_difference8(span.a, span.delta, j, last, d) };
        let all = (1u32 << m) - 1;
        if done & all != all {
            // Lanes near a face take the difference of values half a voxel apart, eight
            // at once (or one by one near the end of the data).
            let mut apart = [[0f32; avx2::LANES]; 3];
            // SAFETY: as above.
            let vector =
                unsafe { s.central_difference_apart8(span.a, span.delta, j, last, &mut apart) };
            for lane in (0..m).filter(|&lane| done & (1 << lane) == 0) {
                let g = if vector {
                    [apart[0][lane], apart[1][lane], apart[2][lane]]
                } else {
                    s.central_difference(span.pos(j + lane as i64))
                };
                for k in 0..3 {
                    d[k][lane] = g[k];
                }
            }
        }
    }

    /// Lay the premultiplied samples `j .. j + m` (`c[channel][lane]`) under what `acc`
    /// holds (its colour partly in `sums`), in order; true when the ray stopped. The sums of
    /// `add` lane by lane, associated as a scan ([`vector::under8`]) and summed per lane
    /// ([`vector::LaneSums`]), so within a few ulps of them; the depth's lane and the stop's
    /// are found on the scan's transmittances, with `add`'s tests.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn composite8(
        &self,
        span: &Span,
        j: i64,
        m: usize,
        c: &vector::Rgba8,
        acc: &mut Accum,
        sums: &mut vector::LaneSums,
    ) -> bool {
        // The opacity only grows along the chunk, so unless it passes one half (for the depth)
        // or the stopping opacity by the chunk's end, the lanes go down without those checks.
        // SAFETY: `vector` (which brought the chunk here) is only set where AVX2 is available.
        let under = unsafe { vector::under8(c, m) };
        let trans = acc.trans * under.through;
        let alpha = 1.0 - trans;
        if alpha < self.dvr.early_stop && (alpha < 0.5 || !acc.depth.is_nan()) {
            // SAFETY: as above.
            unsafe { sums.add(&under, c, acc.trans) };
            acc.trans = trans;
            return false;
        }
        // Where the opacity reaches one half and the stopping opacity, from the scan's
        // transmittances (lane by lane through `add`, this was a few per cent of an opaque
        // render: every ray passes here once or twice).
        // SAFETY: as above.
        let (half, stops) = unsafe { under.reaching(acc.trans, self.dvr.early_stop, m) };
        // A ray that stops takes no lane past its stop (which, for a stopping opacity below
        // one half, may come before the depth's lane).
        let taken = if stops != 0 {
            (2u32 << stops.trailing_zeros()) - 1
        } else {
            u32::MAX
        };
        if acc.depth.is_nan() && half & taken != 0 {
            acc.depth = span.t(j + (half & taken).trailing_zeros() as i64) as f32;
        }
        if stops != 0 {
            let last = stops.trailing_zeros() as usize;
            // SAFETY: as above.
            unsafe {
                sums.add(&under.cut_after(last), c, acc.trans);
                acc.trans = under.trans_after(acc.trans, last);
            }
            acc.done = true;
            return true;
        }
        // SAFETY: as above.
        unsafe { sums.add(&under, c, acc.trans) };
        acc.trans = trans;
        false
    }

    /// Give the end samples among lanes `0..m` of the chunk from sample `jk` (values `v`,
    /// colours `c` from the interior table) their own colours: opacity from the function
    /// itself, corrected for the length each stands for, premultiplied unless lit (the
    /// lighting then multiplies), as [`Self::sample`] has them.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn end_lanes(
        &self,
        tables: &Tables,
        span: &Span,
        jk: i64,
        m: usize,
        v: &[f32; avx2::LANES],
        c: &mut vector::Rgba8,
    ) {
        if jk > 0 && jk + (m as i64) < span.n - 1 {
            return;
        }
        for j in [0, span.n - 1] {
            if j < jk || j >= jk + m as i64 {
                continue;
            }
            let lane = (j - jk) as usize;
            let b = tables.base.lookup(v[lane]);
            let (rgb, a) = if b[3] <= 0.0 {
                ([0.0; 3], 0.0)
            } else {
                let ratio = span.weight(j) / self.dvr.reference_step;
                ([b[0], b[1], b[2]], 1.0 - (1.0 - b[3]).powf(ratio as f32))
            };
            let m = if self.lights.is_some() { 1.0 } else { a };
            for k in 0..3 {
                c[k][lane] = rgb[k] * m;
            }
            c[3][lane] = a;
        }
    }

    /// Interior samples `[j, stop)` in batches of chunks: the values of a batch first, then
    /// (when lit) the gradients of its chunks that are not transparent, then lighting and
    /// compositing. Each stage's gathers for the batch's chunks are independent and overlap;
    /// one chunk's whole work at a time left each gather's memory latency exposed. True when
    /// the ray stopped.
    ///
    /// # Safety
    /// AVX2 must be available (compiled for it, so the chunk kernels inline here).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn interior8(
        &self,
        tables: &Tables,
        span: &Span,
        j: i64,
        stop: i64,
        acc: &mut Accum,
    ) -> bool {
        let mut sums = vector::LaneSums::new();
        // One call site: with two, `trilinear8_inside` was no longer inlined into it.
        let stopped = LIT_BATCH.with_borrow_mut(|scratch| {
            let lit = self.lights.is_some().then_some(scratch);
            // SAFETY: AVX2 is available (this function's contract).
            unsafe { self.interior8_sums(tables, span, j, stop, acc, &mut sums, lit) }
        });
        let rgb = sums.total();
        for k in 0..3 {
            acc.rgb[k] += rgb[k];
        }
        stopped
    }

    /// [`Self::interior8`], the colour the fast chunks add kept in `sums`; `lit` (given when
    /// the samples are lit) holds the lit stages' outputs.
    ///
    /// # Safety
    /// As for [`Self::interior8`].
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn interior8_sums(
        &self,
        tables: &Tables,
        span: &Span,
        mut j: i64,
        stop: i64,
        acc: &mut Accum,
        sums: &mut vector::LaneSums,
        mut lit: Option<&mut LitBatch>,
    ) -> bool {
        const L: usize = avx2::LANES;
        let last = stop - 1;
        let clear = tables.interior.clear_bounds();
        // A run a voxel or more inside needs no clamps or read checks; nor does a batch of a
        // run that ends near a face (as opaque rays' runs often do, long after they stop).
        let run_inside = self
            .field
            .sampler
            .segment_inside([span.pos(j), span.pos(last)], span.margin);
        // Cleared once per run rather than per batch; a batch writes the values of its
        // `chunks` chunks before reading them.
        let mut values = [[0f32; L]; BATCH];
        while j < stop {
            // A ray that may stop soon takes the values of fewer chunks: those past its stop
            // would be gathered for nothing (a fifth of the opaque function's chunks on
            // engine). Two at least, so that gathers still overlap.
            let cap = if self.stop.batch_through(acc.trans) {
                BATCH
            } else {
                (self.stop.horizon(acc.trans).max(0) as usize / L + 2).min(BATCH)
            };
            let n = ((stop - j) as usize).min(cap * L);
            let chunks = n.div_ceil(L);
            // Every lane of the batch lies between samples `j` and `j + n - 1` (a last chunk
            // cut short repeats sample `last`, which is then `j + n - 1`).
            let inside = run_inside
                || self
                    .field
                    .sampler
                    .segment_inside([span.pos(j), span.pos(j + n as i64 - 1)], span.margin);
            let at = |k: usize| (j + (k * L) as i64, (n - k * L).min(L));
            let s = self.field.sampler;
            for (k, v) in values.iter_mut().enumerate().take(chunks) {
                if let Some(lit) = lit.as_deref_mut() {
                    // SAFETY: `vector` is only set where AVX2 is available and the grid is
                    // gatherable.
                    lit.deep[k] = unsafe { s.deep_values8(span.a, span.delta, at(k).0, last, v) };
                    if lit.deep[k].is_some() {
                        continue;
                    }
                }
                // A batch that reaches a face (or starts at one, with its end sample) has
                // most of its chunks inside all the same: half the clamped chunks of an
                // opaque render, four fifths of a faint one's.
                let (jk, m) = at(k);
                if inside
                    || s.segment_inside([span.pos(jk), span.pos(jk + m as i64 - 1)], span.margin)
                {
                    // SAFETY: `vector` is only set where AVX2 is available and the grid is
                    // gatherable; every sample of the chunk lies inside (a short chunk
                    // repeats its last, `jk + m - 1`).
                    unsafe { s.trilinear8_inside(span.a, span.delta, jk, last, v) };
                } else {
                    self.values8(span, at(k).0, last, v);
                }
            }
            debug_assert_eq!(self.lights.is_some(), lit.is_some());
            match (&self.lights, lit.as_deref_mut()) {
                (None, _) | (_, None) => {
                    for (k, v) in values.iter().enumerate().take(chunks) {
                        // A chunk of transparent values adds nothing: no lookup, no scan.
                        // SAFETY: `vector` is only set where AVX2 is available.
                        if unsafe { vector::clear8(v, clear) } {
                            continue;
                        }
                        // SAFETY: as above.
                        let mut c = unsafe { vector::lookup8(&tables.interior, v) };
                        let (jk, m) = at(k);
                        self.end_lanes(tables, span, jk, m, v, &mut c);
                        if self.composite8(span, jk, m, &c, acc, sums) {
                            return true;
                        }
                    }
                }
                (Some(lights), Some(lit)) => {
                    let LitBatch {
                        deep,
                        colours,
                        grads,
                    } = lit;
                    let mut live = [false; BATCH];
                    let gradient = |k: usize, grads: &mut [[f32; L]; 3]| match &deep[k] {
                        // SAFETY: as above, on the rows `deep_values8` left.
                        Some(rows) => unsafe { s.deep_differences8(rows, grads) },
                        None => self.gradients8(span, at(k).0, last, at(k).1, grads),
                    };
                    // Every live chunk of the batch takes its gradient before any is lit, the
                    // gathers overlapping, even those past where the ray stops: taking the
                    // gradients past the horizon one by one, to spare them, left each chunk's
                    // lighting waiting on its own gathers (5-10 % of an opaque shaded render);
                    // the batch is already cut short where the ray can stop soon.
                    for k in 0..chunks {
                        // Transparent values: no lookup, no gradient, nothing added.
                        // SAFETY: as above.
                        if unsafe { vector::clear8(&values[k], clear) } {
                            continue;
                        }
                        // SAFETY: as above.
                        colours[k] = unsafe { vector::lookup8(&tables.interior, &values[k]) };
                        let (jk, m) = at(k);
                        self.end_lanes(tables, span, jk, m, &values[k], &mut colours[k]);
                        // Transparent chunks need no gradient (and add nothing).
                        live[k] = colours[k][3].iter().take(at(k).1).any(|&a| a > 0.0);
                        if live[k] {
                            gradient(k, &mut grads[k]);
                        }
                    }
                    for k in (0..chunks).filter(|&k| live[k]) {
                        // SAFETY: as above.
                        unsafe {
                            vector::light8(lights, &self.field.to_world, &grads[k], &mut colours[k])
                        };
                        let (jk, m) = at(k);
                        if self.composite8(span, jk, m, &colours[k], acc, sums) {
                            return true;
                        }
                    }
                }
            }
            j += n as i64;
        }
        false
    }

    /// The trilinear values of interior samples `j .. j + 8` (lanes past `last` repeat it).
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn values8(&self, span: &Span, j: i64, last: i64, v: &mut [f32; avx2::LANES]) {
        let s = self.field.sampler;
        // SAFETY: `vector` is only set where `avx2::available()` and `gatherable()` hold.
        if !unsafe { s.trilinear8(span.a, span.delta, j, last, v) } {
            for (lane, x) in v.iter_mut().enumerate() {
                *x = s.trilinear(span.pos((j + lane as i64).min(last)));
            }
        }
    }

    fn start() -> Accum {
        Accum {
            rgb: [0.0; 3],
            trans: 1.0,
            depth: f32::NAN,
            next_piece: -1,
            done: false,
        }
    }

    fn plain(&self, span: &Span) -> ([f32; 4], f32) {
        if self.dvr.back_to_front {
            let mut px = [0f32; 4];
            for j in (span.j0..span.j1).rev() {
                let c = self.sample(span, j);
                for k in 0..4 {
                    px[k] = c[k] + (1.0 - c[3]) * px[k];
                }
            }
            return (px, f32::NAN);
        }
        let mut acc = Self::start();
        self.composite(span, span.j0, span.j1, &mut acc);
        acc.pixel()
    }

    /// Front to back over the bricks the transfer function does not leave transparent:
    /// skipped samples would add exactly nothing.
    fn skipping(
        &self,
        ctx: &Context<'_, '_, T>,
        grids: (&MinMaxGrid, &MinMaxGrid),
        visible: &Visible,
        span: &Span,
        hit: bool,
    ) -> ([f32; 4], f32) {
        // Skipped samples add exactly nothing; the runs of visible bricks are composited
        // in order, in batches of chunks.
        let mut acc = Self::start();
        let mut rest = *span;
        if hit && self.tables.is_some() && self.pre.is_none() && self.stop.horizon(1.0) < WINDOW {
            // A ray that can stop soon, at its first visible brick, takes the samples there
            // straight (those in transparent bricks add exactly nothing): most stop within
            // them, and walking the bricks cost more than it saved.
            let end = (span.j0 + WINDOW).min(span.j1);
            self.composite(span, span.j0, end, &mut acc);
            if acc.done || end >= span.j1 {
                return acc.pixel();
            }
            rest.j0 = end;
        }
        let span = &rest;
        ctx.walk_runs(
            grids,
            span,
            |b| visible.get(b),
            self.stop.horizon(acc.trans),
            |j, end| {
                self.composite(span, j, end, &mut acc);
                if acc.done {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(self.stop.horizon(acc.trans))
                }
            },
        );
        acc.pixel()
    }
}

fn iso_ray<T: Voxel>(
    field: &Field<'_, '_, T>,
    ctx: &Context<'_, '_, T>,
    grids: Option<(&MinMaxGrid, &MinMaxGrid)>,
    span: &Span,
    level: f32,
    color: [f32; 3],
    lights: &Lights,
) -> ([f32; 4], f32) {
    let first = |j: i64, end: i64| (j..end).find(|&j| field.value(span.pos(j)) >= level);
    let hit = match grids {
        // Bricks whose largest value is below the level cannot hold the hit.
        Some(grids) => {
            let found = Cell::new(None);
            ctx.walk(
                grids,
                span,
                |b, _| b.range.1 >= level,
                |j, end| {
                    if found.get().is_none() {
                        found.set(first(j, end));
                    }
                },
                |_| found.get().is_none(),
            );
            found.get()
        }
        None => first(span.j0, span.j1),
    };
    let Some(j) = hit else {
        return ([0.0; 4], f32::NAN);
    };
    // Bisect between the sample before (below the level) and this one.
    let at = |t: f64| -> [f32; 3] {
        let f = (t - span.t0) / span.step;
        [0, 1, 2].map(|a| span.a[a] + (f as f32) * span.delta[a])
    };
    let mut t_hit = span.t(j);
    // The sample before lies below the level (else it, or a brick in front, would have the
    // hit); it may belong to the brick in front, whose ghost voxels this brick holds.
    if j > 0 {
        let (mut lo, mut hi) = (span.t(j - 1), span.t(j));
        for _ in 0..12 {
            let mid = 0.5 * (lo + hi);
            if field.sampler.trilinear(at(mid)) >= level {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        t_hit = hi;
    }
    let c = lights.color(color, normal(field.gradient(at(t_hit))));
    ([c[0], c[1], c[2], 1.0], t_hit as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rough_ln_is_within_its_bound() {
        for k in 0..20000 {
            let x = 1e-6f32 * 1.001f32.powi(k);
            assert!((rough_ln(x) - x.ln()).abs() < 0.06, "{x}");
        }
    }

    /// Compositing samples of the largest opacity one by one from any transmittance, the ray
    /// stops just past the horizon (give or take the rough logarithm's error).
    #[test]
    fn the_horizon_bounds_when_a_ray_can_stop() {
        for (peak, ratio, early) in [
            (0.5f32, 1.0f32, 0.99f32),
            (0.02, 0.5, 0.99),
            (0.9, 0.5, 0.95),
        ] {
            let stop = Stopping::new(peak, ratio, early);
            let a = 1.0 - (1.0 - peak).powf(ratio);
            for start in [1.0f32, 0.5, 0.1, 0.02] {
                let h = stop.horizon(start);
                let mut trans = start;
                let mut n = 0i64;
                while 1.0 - trans < early {
                    trans *= 1.0 - a;
                    n += 1;
                }
                // n samples reach the stopping opacity, n - 1 do not; the rough logarithm
                // is off by up to 0.06 / |ln(1 - a)| samples.
                let slack = 1 + (0.06 / (1.0 - a).ln().abs()).ceil() as i64;
                assert!(
                    (h - (n - 1)).abs() <= slack,
                    "{peak} {ratio} {early} {start}: {h} vs {n}"
                );
            }
        }
        assert_eq!(Stopping::new(0.0, 1.0, 0.99).horizon(1.0), i64::MAX);
        assert_eq!(Stopping::new(0.5, 1.0, 1.0).horizon(1.0), i64::MAX);
        assert_eq!(Stopping::new(1.0, 1.0, 0.99).horizon(1.0), 0);
        assert_eq!(Stopping::new(0.5, 1.0, 0.99).horizon(0.005), 0);
    }
}
