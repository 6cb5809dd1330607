//! The colour modes: direct volume rendering through a transfer function (`dvr`) and the
//! ray-cast isosurface (`iso`), both to premultiplied RGBA.
//!
//! DVR is emission-absorption, front to back: each sample's opacity from the transfer function
//! is given per `reference_step` of world length and corrected for the length the sample
//! stands for, `1 - (1 - a)^(w / reference_step)`, so halving the step leaves the picture the
//! same apart from sampling error; the end samples stand for the pieces up to the box faces,
//! so a uniform slab of length L lets `(1 - a)^(L / reference_step)` through, exactly. Rays
//! stop once their opacity reaches `early_stop`. A back-to-front integrator gives the same
//! picture (tests compare them).
//!
//! With skipping on, DVR steps over bricks whose value range the transfer function maps to
//! zero opacity (a constant-time range-maximum over the lookup table); those samples would add
//! exactly nothing, so the picture is the same.
//!
//! Iso steps over bricks whose largest value is below the level.
//!
//! Iso finds the first sample at or above the level, refines the crossing by bisection of the
//! trilinear field, and shades it with Blinn-Phong under a headlight, the normal from the
//! field's gradient (central differences, in world units).

use glam::DVec3;
use rayon::prelude::*;

use crate::camera::Camera;
use crate::error::{ensure_param, Result};
use crate::minmax::{MinMaxGrid, COARSE_SHIFT};
use crate::render::projection::Context;
use crate::render::tiles::{sample_offset, Setup};
use crate::render::RenderSettings;
use crate::sampling::Sampler;
use crate::volume::{AnyVolume, Geometry, Grid, Voxel};
use crate::with_volume;

/// A piecewise-linear RGBA transfer function in data units, sampled into a lookup table.
#[derive(Debug, Clone, PartialEq)]
pub struct TransferFunction {
    lo: f32,
    scale: f32,
    lut: Vec<[f32; 4]>,
}

/// Entries of the lookup table: fine enough for 16-bit data over its whole range.
pub const LUT_SIZE: usize = 65536;

impl TransferFunction {
    /// From control points `(value, [r, g, b, a])` in increasing value order; below the first
    /// and above the last point the end colours hold.
    pub fn from_points(points: &[(f32, [f32; 4])]) -> Result<Self> {
        ensure_param!(
            !points.is_empty(),
            "transfer_function",
            "needs at least one control point"
        );
        for w in points.windows(2) {
            ensure_param!(
                w[0].0 <= w[1].0,
                "transfer_function",
                "control points must be in increasing value order"
            );
        }
        for (v, c) in points {
            ensure_param!(
                v.is_finite(),
                "transfer_function",
                "values must be finite, got {v}"
            );
            ensure_param!(
                c.iter().all(|x| x.is_finite() && (0.0..=1.0).contains(x)),
                "transfer_function",
                "colours and opacities must be in [0, 1], got {c:?}"
            );
        }
        let (lo, hi) = (points[0].0, points[points.len() - 1].0);
        let span = (hi - lo).max(f32::MIN_POSITIVE);
        let lut = (0..LUT_SIZE)
            .map(|k| {
                let v = lo + span * k as f32 / (LUT_SIZE - 1) as f32;
                let i = points.partition_point(|p| p.0 <= v);
                if i == 0 {
                    points[0].1
                } else if i == points.len() {
                    points[points.len() - 1].1
                } else {
                    let (a, b) = (points[i - 1], points[i]);
                    let t = if b.0 > a.0 {
                        (v - a.0) / (b.0 - a.0)
                    } else {
                        1.0
                    };
                    [0, 1, 2, 3].map(|c| a.1[c] + (b.1[c] - a.1[c]) * t)
                }
            })
            .collect();
        Ok(TransferFunction {
            lo,
            scale: (LUT_SIZE - 1) as f32 / span,
            lut,
        })
    }

    /// The table entry of `v` (clamped at the ends); monotone in `v`.
    #[inline(always)]
    fn index(&self, v: f32) -> usize {
        ((v - self.lo) * self.scale + 0.5)
            .max(0.0)
            .min((LUT_SIZE - 1) as f32) as usize
    }

    /// RGBA at `v` (nearest table entry, clamped at the ends; NaN is transparent).
    #[inline(always)]
    pub fn lookup(&self, v: f32) -> [f32; 4] {
        if v.is_nan() {
            return [0.0; 4];
        }
        self.lut[self.index(v)]
    }

    /// The largest opacity over power-of-two runs of entries, for [`AlphaRange`].
    fn alpha_table(&self) -> Vec<Vec<f32>> {
        let mut levels = vec![self.lut.iter().map(|c| c[3]).collect::<Vec<f32>>()];
        let mut width = 1;
        while width * 2 <= LUT_SIZE {
            let prev = &levels[levels.len() - 1];
            let next: Vec<f32> = (0..=LUT_SIZE - 2 * width)
                .map(|k| prev[k].max(prev[k + width]))
                .collect();
            levels.push(next);
            width *= 2;
        }
        levels
    }
}

/// The largest opacity of a transfer function over any value range, in constant time.
pub(crate) struct AlphaRange<'t> {
    tf: &'t TransferFunction,
    levels: Vec<Vec<f32>>,
}

impl<'t> AlphaRange<'t> {
    pub(crate) fn new(tf: &'t TransferFunction) -> Self {
        AlphaRange {
            tf,
            levels: tf.alpha_table(),
        }
    }

    /// The largest opacity the function gives any value in `[lo, hi]`.
    #[inline]
    pub(crate) fn max_alpha(&self, lo: f32, hi: f32) -> f32 {
        if lo > hi {
            return 0.0; // an empty range: a brick of NaNs only, which look up transparent
        }
        let (a, b) = (self.tf.index(lo), self.tf.index(hi));
        let level = (usize::BITS - 1 - (b - a + 1).leading_zeros()) as usize;
        let row = &self.levels[level];
        row[a].max(row[b + 1 - (1 << level)])
    }
}

/// Blinn-Phong lighting under a headlight.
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
}

impl Default for Lighting {
    fn default() -> Self {
        Lighting {
            ambient: 0.2,
            diffuse: 0.7,
            specular: 0.3,
            shininess: 40.0,
        }
    }
}

/// What a colour render draws.
#[derive(Debug, Clone, PartialEq)]
pub enum Look {
    /// Direct volume rendering.
    Dvr {
        /// Colour and opacity per value.
        tf: TransferFunction,
        /// World length the transfer function's opacities are given for.
        reference_step: f64,
        /// Rays stop at this opacity.
        early_stop: f32,
        /// Shade samples by the gradient (Blinn-Phong under a headlight).
        lighting: Option<Lighting>,
        /// Integrate back to front instead (same picture; for tests).
        back_to_front: bool,
    },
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
    pub camera: crate::camera::ResolvedCamera,
}

/// Render `volume` in colour.
pub fn render_rgba(
    volume: &AnyVolume<'_>,
    camera: &Camera,
    settings: &RenderSettings,
    look: &Look,
) -> Result<RgbaImage> {
    settings.validate()?;
    if let Look::Dvr {
        reference_step,
        early_stop,
        ..
    } = look
    {
        ensure_param!(
            reference_step.is_finite() && *reference_step > 0.0,
            "reference_step",
            "must be positive"
        );
        ensure_param!(
            (0.0..=1.0).contains(early_stop),
            "early_stop",
            "must be in [0, 1], got {early_stop}"
        );
    }
    if let Look::Iso { level, .. } = look {
        ensure_param!(level.is_finite(), "level", "must be finite, got {level}");
    }
    let dims = volume.dims();
    let geometry = *volume.geometry();
    let global = crate::render::GlobalGrid { dims, geometry };
    let step = settings.resolve_step(&global)?;
    let rc = camera.resolve(&geometry.box_corners(dims))?;
    let run =
        || with_volume!(volume, v => shade_all(&v.grid, &geometry, &rc, settings, look, step));
    crate::threads::with_threads(settings.threads, run)
}

fn shade_all<T: Voxel>(
    grid: &Grid<'_, T>,
    geometry: &Geometry,
    rc: &crate::camera::ResolvedCamera,
    settings: &RenderSettings,
    look: &Look,
    step: f64,
) -> RgbaImage {
    let setup = Setup::whole(geometry, grid.dims(), step);
    let sampler = Sampler::new(grid);
    // Empty-space skipping for DVR: bricks the transfer function leaves transparent.
    let dvr_skip = match look {
        Look::Dvr {
            tf,
            back_to_front: false,
            ..
        } if settings.skipping => Some(AlphaRange::new(tf)),
        _ => None,
    };
    let want_grids = dvr_skip.is_some() || (settings.skipping && matches!(look, Look::Iso { .. }));
    let fine = want_grids.then(|| MinMaxGrid::build(grid));
    let coarse = fine.as_ref().map(|f| f.coarsen(COARSE_SHIFT));
    let grids = fine.as_ref().zip(coarse.as_ref());
    let ctx = Context::new(&sampler, grids, None, settings);
    let (w, h) = (rc.width, rc.height);
    let inv_spacing = DVec3::from_array(geometry.spacing).recip();
    let dir = glam::DMat3::from_cols_array_2d(&geometry.direction);
    let light = -rc.forward;
    let mut rgba = vec![0f32; w * h * 4];
    let mut depth = vec![f32::NAN; w * h];
    rgba.par_chunks_mut(w * 4)
        .zip(depth.par_chunks_mut(w))
        .enumerate()
        .for_each(|(row, (line, dline))| {
            for col in 0..w {
                let s = sample_offset(settings.jitter_seed, row * w + col);
                let Some((span, _)) = setup.span(rc, row, col, s) else {
                    continue;
                };
                let sample = |p: [f32; 3]| sampler.sample(p, settings.interpolation);
                // World-space normal toward lower values at index position p.
                let normal = |p: [f32; 3]| -> DVec3 {
                    let mut g = [0f64; 3];
                    for a in 0..3 {
                        let (mut lo, mut hi) = (p, p);
                        lo[a] -= 0.5;
                        hi[a] += 0.5;
                        g[a] = (sampler.trilinear(hi) - sampler.trilinear(lo)) as f64;
                    }
                    (-(dir * (DVec3::from_array(g) * inv_spacing))).normalize_or_zero()
                };
                let lit = |c: [f32; 3], n: DVec3, l: &Lighting| -> [f32; 3] {
                    let ndl = n.dot(light).abs() as f32; // two-sided headlight
                    let spec = l.specular * ndl.powf(l.shininess);
                    c.map(|x| (x * (l.ambient + l.diffuse * ndl) + spec).min(1.0))
                };
                let mut px = [0f32; 4];
                let mut d = f32::NAN;
                match look {
                    Look::Dvr {
                        tf,
                        reference_step,
                        early_stop,
                        lighting,
                        back_to_front,
                    } => {
                        let sample_rgba = |j: i64| -> [f32; 4] {
                            let p = span.pos(j);
                            let c = tf.lookup(sample(p));
                            if c[3] <= 0.0 {
                                return [0.0; 4];
                            }
                            let a =
                                1.0 - (1.0 - c[3]).powf((span.weight(j) / reference_step) as f32);
                            let rgb = match lighting {
                                Some(l) => lit([c[0], c[1], c[2]], normal(p), l),
                                None => [c[0], c[1], c[2]],
                            };
                            [rgb[0] * a, rgb[1] * a, rgb[2] * a, a]
                        };
                        if *back_to_front {
                            for j in (span.j0..span.j1).rev() {
                                let c = sample_rgba(j);
                                for k in 0..4 {
                                    px[k] = c[k] + (1.0 - c[3]) * px[k];
                                }
                            }
                        } else {
                            // Front to back over `[j, end)`; true once the ray is opaque enough.
                            let composite =
                                |j: i64, end: i64, px: &mut [f32; 4], d: &mut f32| -> bool {
                                    for j in j..end {
                                        let c = sample_rgba(j);
                                        let t = 1.0 - px[3];
                                        for k in 0..4 {
                                            px[k] += t * c[k];
                                        }
                                        if d.is_nan() && px[3] >= 0.5 {
                                            *d = span.t(j) as f32;
                                        }
                                        if px[3] >= *early_stop {
                                            return true;
                                        }
                                    }
                                    false
                                };
                            match (grids, &dvr_skip) {
                                (Some(grids), Some(alpha)) => {
                                    // Skipped samples are transparent: they would add exactly 0.
                                    let state = std::cell::Cell::new((px, d, false));
                                    ctx.walk(
                                        grids,
                                        &span,
                                        |r, _| alpha.max_alpha(r.0, r.1) > 0.0,
                                        |j, end| {
                                            let (mut p, mut dd, _) = state.get();
                                            let done = composite(j, end, &mut p, &mut dd);
                                            state.set((p, dd, done));
                                        },
                                        |_| !state.get().2,
                                    );
                                    (px, d, _) = state.get();
                                }
                                _ => {
                                    composite(span.j0, span.j1, &mut px, &mut d);
                                }
                            }
                        }
                    }
                    Look::Iso {
                        level,
                        color,
                        lighting,
                    } => {
                        let first =
                            |j: i64, end: i64| (j..end).find(|&j| sample(span.pos(j)) >= *level);
                        let hit = match grids {
                            // Bricks whose largest value is below the level cannot hold the hit.
                            Some(grids) => {
                                let found = std::cell::Cell::new(None);
                                ctx.walk(
                                    grids,
                                    &span,
                                    |r, _| r.1 >= *level,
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
                        if let Some(j) = hit {
                            // Bisect between the sample before (below the level) and this one.
                            let at = |t: f64| -> [f32; 3] {
                                let f = (t - span.t0) / span.step;
                                [0, 1, 2].map(|a| span.a[a] + (f as f32) * span.delta[a])
                            };
                            let mut t_hit = span.t(j);
                            if j > span.j0 {
                                let (mut lo, mut hi) = (span.t(j - 1), span.t(j));
                                for _ in 0..12 {
                                    let mid = 0.5 * (lo + hi);
                                    if sampler.trilinear(at(mid)) >= *level {
                                        hi = mid;
                                    } else {
                                        lo = mid;
                                    }
                                }
                                t_hit = hi;
                            }
                            let c = lit(*color, normal(at(t_hit)), lighting);
                            px = [c[0], c[1], c[2], 1.0];
                            d = t_hit as f32;
                        }
                    }
                }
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
