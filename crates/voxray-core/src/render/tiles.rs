//! The tile loop: pixels in 16 x 16 tiles on a rayon pool, each ray set up in index space.
//!
//! Every pixel is a pure function of its inputs (its jitter comes from a hash of the seed and
//! the pixel index), so the image is the same whatever the thread count or the order tiles run.

use glam::DVec3;
use rayon::prelude::*;

use crate::camera::ResolvedCamera;
use crate::clip::{clip_interval, Clipping};
use crate::error::Result;
use crate::minmax::CellBounds;
use crate::prepared::{BrickLevels, Prepared};
use crate::ray::intersect_box_inv;
use crate::render::brick::{Brick, GlobalGrid, Partial};
use crate::render::footprint::{Footprints, Layout};
use crate::render::projection::{self, Span};
use crate::render::{Mode, RenderSettings};
use crate::sampling::Interpolation;
use crate::sampling::Sampler;
use crate::volume::Voxel;

/// Tile side in pixels.
pub(crate) const TILE: usize = 16;

/// The per-pixel offset of samples within a step: 0.5, or a seeded hash in `[0, 1)`.
#[inline]
pub(crate) fn sample_offset(seed: Option<u64>, pixel: usize) -> f64 {
    match seed {
        None => 0.5,
        Some(seed) => {
            // splitmix64 of the seed and pixel index.
            let mut z = seed ^ (pixel as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64
        }
    }
}

/// `ceil(x)` without a libm call (baseline x86-64 has no rounding instruction); exact for
/// `|x| < 2^52`, far beyond any sample count.
#[inline]
fn ceil(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t < x {
        t + 1.0
    } else {
        t
    }
}

/// Fixed per render: the index-space transform and the boxes.
pub(crate) struct Setup {
    world_to_index: glam::DMat3,
    origin: DVec3,
    global_hi: [f64; 3],
    brick_lo: [f64; 3],
    brick_hi: [f64; 3],
    step: f64,
    /// Clip half-spaces in index space (see [`crate::clip`]).
    clip: Vec<[f64; 4]>,
    /// Parallel rays, in index space: the same direction for every pixel, and origins
    /// affine in the pixel.
    parallel: Option<Parallel>,
}

/// The index-space rays of an orthographic camera: through pixel `(row, col)`,
/// `base + col * per_col + row * per_row + t * dir`.
struct Parallel {
    base: DVec3,
    per_col: DVec3,
    per_row: DVec3,
    dir: [f64; 3],
    inv: [f64; 3],
}

impl Setup {
    /// The setup for the brick owning voxels `[lo, hi)` of `global`.
    pub(crate) fn for_brick(
        global: &GlobalGrid,
        lo: [usize; 3],
        hi: [usize; 3],
        step: f64,
        clipping: &Clipping,
        camera: &ResolvedCamera,
    ) -> Self {
        let g = &global.geometry;
        let world_to_index = g.index_to_world_linear().inverse();
        let origin = DVec3::from_array(g.origin);
        let parallel = (!camera.perspective).then(|| {
            // As `ResolvedCamera::ray`: u = (col + 0.5 - w / 2) pixel, v = (h / 2 - row - 0.5)
            // pixel, origin = eye + u right + v up.
            let right = world_to_index * (camera.right * camera.pixel);
            let up = world_to_index * (camera.up * camera.pixel);
            let (w, h) = (camera.width as f64, camera.height as f64);
            let dir = (world_to_index * camera.forward).to_array();
            Parallel {
                base: world_to_index * (camera.eye - origin)
                    + right * (0.5 - w / 2.0)
                    + up * (h / 2.0 - 0.5),
                per_col: right,
                per_row: -up,
                dir,
                inv: dir.map(|d| if d == 0.0 { 0.0 } else { 1.0 / d }),
            }
        });
        Setup {
            world_to_index,
            origin,
            parallel,
            global_hi: global.dims.map(|n| n as f64 - 0.5),
            brick_lo: lo.map(|n| n as f64 - 0.5),
            brick_hi: hi.map(|n| n as f64 - 0.5),
            step,
            clip: clipping.half_spaces(g),
        }
    }

    /// The span of samples this brick owns on the ray through `(row, col)` and its global
    /// chord length (inside the box, the clip surfaces and `t_max`), or `None` when the ray
    /// misses what is left of the volume.
    pub(crate) fn span(
        &self,
        camera: &ResolvedCamera,
        row: usize,
        col: usize,
        s: f64,
        t_max: f64,
    ) -> Option<(Span, f64)> {
        let (o, d, inv) = match &self.parallel {
            Some(p) => {
                let o = p.base + p.per_col * col as f64 + p.per_row * row as f64;
                (o.to_array(), p.dir, p.inv)
            }
            None => {
                let ray = camera.ray(row as f64, col as f64);
                let o = self.world_to_index * (ray.origin - self.origin);
                let d = (self.world_to_index * ray.dir).to_array();
                (
                    o.to_array(),
                    d,
                    d.map(|d| if d == 0.0 { 0.0 } else { 1.0 / d }),
                )
            }
        };
        let (t_in, t_out) = intersect_box_inv(o, d, inv, [-0.5; 3], self.global_hi, 0.0, t_max)?;
        let (t_in, t_out) = clip_interval(&self.clip, o, d, t_in, t_out)?;
        if t_out <= t_in {
            return None;
        }
        let chord = t_out - t_in;
        let step = self.step;
        // Global samples t_k = (k + s) step in [t_in, t_out); none fit: one at the midpoint.
        let kf = ceil(t_in / step - s);
        let k_end = ceil(t_out / step - s);
        let (t0, n) = if k_end > kf {
            ((kf + s) * step, (k_end - kf) as i64)
        } else {
            (0.5 * (t_in + t_out), 1)
        };
        let whole = self.brick_lo == [-0.5; 3] && self.brick_hi == self.global_hi;
        let owned = if whole {
            Some((t_in, t_out))
        } else {
            intersect_box_inv(o, d, inv, self.brick_lo, self.brick_hi, t_in, t_out)
        };
        let (j0, j1) = match owned {
            None => (0, 0),
            Some((ta, tb)) => {
                let first = |t: f64| (ceil((t - t0) / step) as i64).clamp(0, n);
                // The brick holding the box entry (exit) takes the first (last) sample whatever
                // the rounding of t0; inner faces split by the same formula on both sides.
                let j0 = if ta <= t_in { 0 } else { first(ta) };
                let j1 = if tb >= t_out { n } else { first(tb) };
                (j0, j1)
            }
        };
        let at = |t: f64| {
            let p = DVec3::from_array(o) + DVec3::from_array(d) * t;
            p.as_vec3().to_array()
        };
        let delta = (DVec3::from_array(d) * step).as_vec3().to_array();
        let a = at(t0);
        // Positions a + j * delta are rounded in f32: a few ulps of the largest coordinate.
        let reach = (0..3)
            .map(|i| a[i].abs().max((a[i] + n as f32 * delta[i]).abs()))
            .fold(1.0, f32::max);
        let margin = 8.0 * f32::EPSILON * reach;
        let span = Span {
            a,
            delta,
            j0,
            j1,
            n,
            t0,
            step,
            t_in,
            t_out,
            margin,
        };
        Some((span, chord))
    }
}

/// Render `brick` into a partial image, tiles in parallel; the skipping bricks from
/// `prepared` when given (it must be the brick's, which is then the whole volume).
pub(crate) fn render_tiles<T: Voxel>(
    brick: &Brick<'_, T>,
    global: &GlobalGrid,
    camera: &ResolvedCamera,
    settings: &RenderSettings,
    step: f64,
    prepared: Option<&Prepared>,
) -> Result<Partial> {
    let setup = Setup::for_brick(global, brick.lo, brick.hi, step, &settings.clipping, camera);
    let run = || -> Result<Partial> {
        let built;
        let levels = match (settings.skipping, prepared) {
            (false, _) => None,
            (true, Some(p)) => Some(p.bricks(&brick.grid)?),
            (true, None) => {
                built = BrickLevels::build(&brick.grid);
                Some(&built)
            }
        };
        let mm = levels.map(BrickLevels::pair);
        let fine = mm.map(|(f, _)| f);
        let extreme = matches!(settings.mode, Mode::Mip | Mode::Minip);
        let built_cells;
        let max = settings.mode == Mode::Mip;
        let cells = match (
            settings.skipping && extreme && settings.interpolation == Interpolation::Trilinear,
            prepared,
        ) {
            (false, _) => None,
            (true, Some(p)) => Some(p.cell_bounds(&brick.grid, max)?),
            (true, None) => {
                built_cells = CellBounds::build(&brick.grid, max);
                Some(&built_cells)
            }
        };
        let sampler = Sampler::with_offset(&brick.grid, brick.offset);
        let ctx = projection::Context::new(&sampler, mm, cells, settings);
        let (w, h) = (camera.width, camera.height);
        let (tx, ty) = (w.div_ceil(TILE), h.div_ceil(TILE));
        // MIP and MinIP under parallel rays go brick by brick (see `footprint`).
        let footprints = match (fine, settings.mode) {
            (Some(fine), Mode::Mip | Mode::Minip) if !camera.perspective && object_order() => {
                let layout = Layout {
                    mm: fine,
                    offset: brick.offset,
                    global_dims: global.dims,
                    geometry: &global.geometry,
                    tile: TILE,
                    tiles: [tx, ty],
                };
                Some(if settings.mode == Mode::Mip {
                    Footprints::extremes::<true>(&layout, camera)
                } else {
                    Footprints::extremes::<false>(&layout, camera)
                })
            }
            _ => None,
        };
        let tiles: Vec<Vec<(f64, f32, f32)>> = (0..tx * ty)
            .into_par_iter()
            .map(|t| {
                let (r0, c0) = ((t / tx) * TILE, (t % tx) * TILE);
                let mut out = Vec::with_capacity(TILE * TILE);
                if let Some(fp) = footprints.as_ref() {
                    let cols = (c0 + TILE).min(w) - c0;
                    let mut spans = Vec::with_capacity(TILE * TILE);
                    let mut chords = Vec::with_capacity(TILE * TILE);
                    for row in r0..(r0 + TILE).min(h) {
                        for col in c0..c0 + cols {
                            let s = sample_offset(settings.jitter_seed, row * w + col);
                            let hit = setup.span(camera, row, col, s, f64::INFINITY);
                            chords.push(hit.map_or(0.0, |(_, c)| c as f32));
                            spans.push(hit.map(|(span, _)| span));
                        }
                    }
                    let mut vd = Vec::with_capacity(TILE * TILE);
                    if settings.mode == Mode::Mip {
                        fp.tile::<true, T>(&ctx, t, (r0, c0), cols, &spans, &mut vd);
                    } else {
                        fp.tile::<false, T>(&ctx, t, (r0, c0), cols, &spans, &mut vd);
                    }
                    out.extend(vd.iter().zip(&chords).map(|(&(v, d), &c)| (v, d, c)));
                    return out;
                }
                // The depths of the pixels to the left and above: hints where this one's
                // extreme lies. They come from the tile's own order, so they cannot make the
                // image depend on threads.
                let mut above = [f32::NAN; TILE];
                for row in r0..(r0 + TILE).min(h) {
                    let mut left = f32::NAN;
                    for col in c0..(c0 + TILE).min(w) {
                        let s = sample_offset(settings.jitter_seed, row * w + col);
                        let up = above[col - c0];
                        let (v, depth, chord) = match setup.span(camera, row, col, s, f64::INFINITY)
                        {
                            None => (Partial::empty_value(settings.mode), f32::NAN, 0.0),
                            Some((span, chord)) => {
                                let (v, depth) = ctx.integrate(&span, [left, up]);
                                (v, depth, chord as f32)
                            }
                        };
                        (left, above[col - c0]) = (depth, depth);
                        out.push((v, depth, chord));
                    }
                }
                out
            })
            .collect();
        let pixels = untile(&tiles, w, h);
        let value = pixels.par_iter().map(|p| p.0).collect();
        let depth = pixels.par_iter().map(|p| p.1).collect();
        let chord = pixels.par_iter().map(|p| p.2).collect();
        let want_depth = settings.depth && matches!(settings.mode, Mode::Mip | Mode::Minip);
        Ok(Partial {
            mode: settings.mode,
            camera: *camera,
            step,
            value,
            depth: want_depth.then_some(depth),
            chord,
        })
    };
    crate::threads::with_threads(settings.threads, run)?
}

/// The pixels of `tiles` (each row-major over its tile, tiles row-major over the image) in
/// image order, row-major over `w x h`; in parallel over rows of tiles.
pub(crate) fn untile<P: Copy + Default + Send + Sync>(
    tiles: &[Vec<P>],
    w: usize,
    h: usize,
) -> Vec<P> {
    let tx = w.div_ceil(TILE);
    let mut out = vec![P::default(); w * h];
    out.par_chunks_mut(w * TILE)
        .enumerate()
        .for_each(|(tr, band)| {
            for (tc, tile) in tiles[tr * tx..(tr + 1) * tx].iter().enumerate() {
                let c0 = tc * TILE;
                let cols = (c0 + TILE).min(w) - c0;
                for (r, row) in tile.chunks(cols).enumerate() {
                    band[r * w + c0..r * w + c0 + cols].copy_from_slice(row);
                }
            }
        });
    out
}

/// Whether orthographic renders use brick footprints (object-order MIP and MinIP, DVR first
/// hits): yes unless `VOXRAY_OBJECT_ORDER=0` (read once), for comparing the two paths.
pub(crate) fn object_order() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var("VOXRAY_OBJECT_ORDER").map_or(true, |v| v != "0"))
}
