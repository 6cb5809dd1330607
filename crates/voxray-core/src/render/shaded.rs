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
//! exactly nothing, so the picture is the same. Iso steps over bricks whose largest value is
//! below the level.
//!
//! Iso finds the first sample at or above the level, refines the crossing by bisection of the
//! trilinear field, and shades it, the normal from the field's gradient (central differences,
//! in world units).

use std::cell::Cell;

use glam::{DMat3, DVec3, Mat3, Vec3};
use rayon::prelude::*;

use crate::camera::{Camera, ResolvedCamera};
use crate::error::{ensure_param, Result};
use crate::minmax::{MinMaxGrid, COARSE_SHIFT};
use crate::render::lighting::{Lighting, Lights};
use crate::render::projection::{Context, Span};
use crate::render::tiles::{sample_offset, Setup};
use crate::render::transfer::{
    AlphaRange, Curve, PreIntegrated, StepTable, TransferFunction, TransferFunction2D,
};
use crate::render::RenderSettings;
use crate::render::{Brick, GlobalGrid};
use crate::sampling::{Interpolation, Sampler};
use crate::volume::{AnyVolume, Voxel};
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
    let run = || with_volume!(volume, v => shade_brick(&Brick::whole(v.grid), &global, &rc, settings, look, step, far));
    crate::threads::with_threads(settings.threads, run)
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
    let run = || shade_brick(brick, global, &rc, settings, &look, step, None);
    crate::threads::with_threads(settings.threads, run)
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
type RayShader<'a> = Box<dyn Fn(&Span) -> ([f32; 4], f32) + Sync + 'a>;

/// The shading normal from a gradient: toward lower values, unit length (zero if flat).
#[inline]
fn normal(g: Vec3) -> Vec3 {
    (-g).normalize_or_zero()
}

#[allow(clippy::too_many_arguments)]
fn shade_brick<T: Voxel>(
    brick: &Brick<'_, T>,
    global: &GlobalGrid,
    rc: &ResolvedCamera,
    settings: &RenderSettings,
    look: &Look,
    step: f64,
    far: Option<&[f32]>,
) -> RgbaImage {
    let geometry = &global.geometry;
    let grid = &brick.grid;
    let setup = Setup::for_brick(global, brick.lo, brick.hi, step, &settings.clipping);
    let sampler = Sampler::with_offset(grid, brick.offset);
    let field = Field {
        sampler: &sampler,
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
    let fine = want_grids.then(|| MinMaxGrid::build(grid));
    let coarse = fine.as_ref().map(|f| f.coarsen(COARSE_SHIFT));
    let grids = fine.as_ref().zip(coarse.as_ref());
    let ctx = Context::new(&sampler, grids, None, settings);
    let ray_shader: RayShader<'_> = match look {
        Look::Dvr(dvr) => {
            let alpha = grids.map(|_| match &dvr.classify {
                Classify::Value(tf) => tf.alpha_range(),
                Classify::ValueGradient(tf) => tf.alpha_range(),
            });
            let pre = match (&dvr.classify, dvr.preintegrated) {
                (Classify::Value(tf), true) => {
                    Some(PreIntegrated::new(tf, dvr.reference_step, step))
                }
                _ => None,
            };
            // Interior samples all stand for one step: their opacity correction is tabled.
            let interior = match (&dvr.classify, &dvr.gradient_opacity) {
                (Classify::Value(tf), None) => {
                    Some(tf.for_step((step / dvr.reference_step) as f32, dvr.lighting.is_none()))
                }
                _ => None,
            };
            let ray = DvrRay {
                dvr,
                field: &field,
                lights: dvr.lighting.map(|l| Lights::new(&l, rc.forward)),
                pre,
                interior,
            };
            Box::new(move |span: &Span| match (grids, &alpha) {
                (Some(grids), Some(alpha)) => ray.skipping(&ctx, grids, alpha, span),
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
            Box::new(move |span: &Span| iso_ray(field, ctx, grids, span, *level, *color, &lights))
        }
    };
    let (w, h) = (rc.width, rc.height);
    let mut rgba = vec![0f32; w * h * 4];
    let mut depth = vec![f32::NAN; w * h];
    rgba.par_chunks_mut(w * 4)
        .zip(depth.par_chunks_mut(w))
        .enumerate()
        .for_each(|(row, (line, dline))| {
            for col in 0..w {
                let s = sample_offset(settings.jitter_seed, row * w + col);
                let t_max = far.map_or(f64::INFINITY, |f| {
                    let t = f[row * w + col];
                    if t.is_nan() {
                        f64::INFINITY
                    } else {
                        t as f64
                    }
                });
                let Some((span, _)) = setup.span(rc, row, col, s, t_max) else {
                    continue;
                };
                let (px, d) = ray_shader(&span);
                line[col * 4..col * 4 + 4].copy_from_slice(&px);
                dline[col] = d;
            }
        });
    RgbaImage {
        rgba,
        depth,
        camera: *rc,
    }
}

/// The running state of one DVR ray.
#[derive(Clone, Copy)]
struct Accum {
    px: [f32; 4],
    depth: f32,
    /// The next pre-integration piece to composite (pieces are numbered from -1).
    next_piece: i64,
    done: bool,
}

/// One DVR ray's integrator.
struct DvrRay<'r, 's, 'a, T> {
    dvr: &'r Dvr,
    field: &'r Field<'s, 'a, T>,
    lights: Option<Lights>,
    pre: Option<PreIntegrated>,
    /// 1D functions without gradient opacity: the corrected table of interior samples.
    interior: Option<StepTable>,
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
        if let Some(table) = &self.interior {
            if j > 0 && j < span.n - 1 {
                let c = table.lookup(self.field.value(p));
                if c[3] <= 0.0 {
                    return [0.0; 4];
                }
                return match &self.lights {
                    None => c,
                    Some(l) => {
                        let rgb = l.color([c[0], c[1], c[2]], normal(self.field.gradient(p)));
                        [rgb[0] * c[3], rgb[1] * c[3], rgb[2] * c[3], c[3]]
                    }
                };
            }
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
        let add = |c: [f32; 4], t: f64, acc: &mut Accum| -> bool {
            let keep = 1.0 - acc.px[3];
            for k in 0..4 {
                acc.px[k] += keep * c[k];
            }
            if acc.depth.is_nan() && acc.px[3] >= 0.5 {
                acc.depth = t as f32;
            }
            acc.px[3] >= self.dvr.early_stop
        };
        match &self.pre {
            None => {
                for j in j..end {
                    if add(self.sample(span, j), span.t(j), acc) {
                        acc.done = true;
                        return;
                    }
                }
            }
            Some(pre) => {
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
                    if add(self.piece(pre, span, k), t, acc) {
                        acc.done = true;
                        return;
                    }
                }
            }
        }
    }

    fn start() -> Accum {
        Accum {
            px: [0.0; 4],
            depth: f32::NAN,
            next_piece: -1,
            done: false,
        }
    }

    fn plain(&self, span: &Span) -> ([f32; 4], f32) {
        let mut acc = Self::start();
        if self.dvr.back_to_front {
            for j in (span.j0..span.j1).rev() {
                let c = self.sample(span, j);
                for k in 0..4 {
                    acc.px[k] = c[k] + (1.0 - c[3]) * acc.px[k];
                }
            }
            return (acc.px, f32::NAN);
        }
        self.composite(span, span.j0, span.j1, &mut acc);
        (acc.px, acc.depth)
    }

    /// Front to back over the bricks the transfer function does not leave transparent:
    /// skipped samples would add exactly nothing.
    fn skipping(
        &self,
        ctx: &Context<'_, '_, T>,
        grids: (&MinMaxGrid, &MinMaxGrid),
        alpha: &AlphaRange,
        span: &Span,
    ) -> ([f32; 4], f32) {
        let state = Cell::new(Self::start());
        ctx.walk(
            grids,
            span,
            |r, _| alpha.max_alpha(r.0, r.1) > 0.0,
            |j, end| {
                let mut acc = state.get();
                self.composite(span, j, end, &mut acc);
                state.set(acc);
            },
            |_| !state.get().done,
        );
        let acc = state.get();
        (acc.px, acc.depth)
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
                |r, _| r.1 >= level,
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
