//! The one tile driver: every render's pixels in 16 x 16 tiles, a band of tile rows per task on
//! the rayon pool, each pixel's ray set up in index space ([`Setup::span`]) and handed to the
//! mode's integrator ([`Integrator`]), the result written in place into the image ([`Film`]).
//!
//! Footprints ([`Footprints`]) let the driver skip work: a tile that no listed block's
//! footprint meets is left at the miss value, and with first hits each ray starts at its first
//! sample in a visible block. An integrator that takes whole tiles in object order
//! (the plan chose object order, [`Skip::Tiles`]) gets the tile's rays at once.
//!
//! Every pixel is a pure function of its inputs (its jitter comes from a hash of the seed and
//! the pixel index; scratch state runs in a tile's own order), so the image is the same
//! whatever the thread count or the order tasks run. A task is a band of tile rows (or a
//! piece of one, when the image has too few bands for the workers); tasks go heaviest first
//! when the footprints say where the work is: the work sits in the bands the volume's middle
//! projects to, and a heavy band taken last leaves the other workers idle. One task at a time
//! per steal, so that a worker that runs dry takes a band, not half the image.

use rayon::prelude::*;

use crate::camera::ResolvedCamera;
use crate::cancel::Cancel;
use crate::error::{try_reserve, Error, Result};
use crate::render::integrate::{ColorPixel, Integrator, ProjectionPixel, Ray};
use crate::render::span::{sample_offset, Setup, Span};
use crate::render::traversal::footprint::Footprints;
use crate::render::TILE;

/// How the driver uses footprints.
#[derive(Clone, Copy)]
pub(crate) enum Skip<'f> {
    /// Every tile, every ray from its span's start.
    Nothing,
    /// Tiles no footprint meets are skipped, and rays start at their first hit.
    FirstHits(&'f Footprints),
    /// The integrator takes whole tiles from the footprints.
    Tiles(&'f Footprints),
}

/// What the driver needs besides the integrator: the rays and how to skip.
pub(crate) struct Pass<'p> {
    pub setup: &'p Setup,
    pub camera: &'p ResolvedCamera,
    pub jitter: Option<u64>,
    /// Per pixel, the ray parameter where the ray stops (NaN: no limit).
    pub far: Option<&'p [f32]>,
    pub skip: Skip<'p>,
    /// Where the sampled grid's voxel `(0, 0, 0)` sits (first hits).
    pub offset: [f32; 3],
    /// First hits may take eight rays at a time through the AVX2 kernels.
    pub vector: bool,
    /// Set by the caller to stop the render.
    pub cancel: Option<&'p Cancel>,
}

/// An image being written: planes of values allocated up front, each pixel written by one
/// task (see [`drive`]).
pub(crate) trait Film: Sync {
    /// What one pixel holds.
    type Pixel: Copy;
    /// Allocate the planes of a `width x height` image.
    fn new(width: usize, height: usize) -> Result<Self>
    where
        Self: Sized;
    /// Set pixel `i` (row-major).
    ///
    /// # Safety
    /// `i < width * height`, and no other thread touches pixel `i` meanwhile.
    unsafe fn put(&self, i: usize, p: Self::Pixel);
    /// Mark every plane written.
    ///
    /// # Safety
    /// Every pixel has been [`Self::put`], and no [`Self::put`] is still running.
    unsafe fn written(&mut self);
}

/// The start of `n` slots of spare capacity of `v`, for a plane written pixel by pixel
/// (allocated fallibly: an image the machine cannot hold is an error, not an abort).
fn plane<V>(v: &mut Vec<V>, n: usize) -> Result<*mut V> {
    try_reserve(v, n, "the image")?;
    Ok(v.as_mut_ptr())
}

/// A raw plane pointer that tasks share; each writes only its own pixels (see [`Film::put`]).
#[derive(Clone, Copy)]
struct Plane<V>(*mut V);

// SAFETY: a `Plane` is only written through, by `Film::put`, whose contract gives every pixel
// to one thread at a time; the pointer stays valid while its film (which owns the vector and
// never reallocates it before `written`) lives.
unsafe impl<V: Send> Sync for Plane<V> {}
// SAFETY: as above.
unsafe impl<V: Send> Send for Plane<V> {}

/// A projection's image: per pixel the value, the depth of the extreme and the chord.
pub(crate) struct ProjectionFilm {
    n: usize,
    pub value: Vec<f64>,
    pub depth: Vec<f32>,
    pub chord: Vec<f32>,
    planes: (Plane<f64>, Plane<f32>, Plane<f32>),
}

impl Film for ProjectionFilm {
    type Pixel = ProjectionPixel;

    fn new(width: usize, height: usize) -> Result<Self> {
        let n = width * height;
        let (mut value, mut depth, mut chord) = (Vec::new(), Vec::new(), Vec::new());
        let planes = (
            Plane(plane(&mut value, n)?),
            Plane(plane(&mut depth, n)?),
            Plane(plane(&mut chord, n)?),
        );
        Ok(ProjectionFilm {
            n,
            value,
            depth,
            chord,
            planes,
        })
    }

    #[inline]
    unsafe fn put(&self, i: usize, (v, d, c): ProjectionPixel) {
        debug_assert!(i < self.n);
        // SAFETY: `i < n`, the capacity reserved for each plane, and the caller gives pixel
        // `i` to this thread alone.
        unsafe {
            self.planes.0 .0.add(i).write(v);
            self.planes.1 .0.add(i).write(d);
            self.planes.2 .0.add(i).write(c);
        }
    }

    unsafe fn written(&mut self) {
        // SAFETY: the caller wrote all `n` pixels of every plane, within its reserved capacity.
        unsafe {
            self.value.set_len(self.n);
            self.depth.set_len(self.n);
            self.chord.set_len(self.n);
        }
    }
}

/// A colour image: premultiplied RGBA and depth.
pub(crate) struct ColorFilm {
    n: usize,
    pub rgba: Vec<f32>,
    pub depth: Vec<f32>,
    planes: (Plane<f32>, Plane<f32>),
}

impl Film for ColorFilm {
    type Pixel = ColorPixel;

    fn new(width: usize, height: usize) -> Result<Self> {
        let n = width * height;
        let (mut rgba, mut depth) = (Vec::new(), Vec::new());
        let planes = (
            Plane(plane(&mut rgba, 4 * n)?),
            Plane(plane(&mut depth, n)?),
        );
        Ok(ColorFilm {
            n,
            rgba,
            depth,
            planes,
        })
    }

    #[inline]
    unsafe fn put(&self, i: usize, (c, d): ColorPixel) {
        debug_assert!(i < self.n);
        // SAFETY: as for `ProjectionFilm::put` (the RGBA plane holds `4 n` values).
        unsafe {
            self.planes
                .0
                 .0
                .add(4 * i)
                .cast::<[f32; 4]>()
                .write_unaligned(c);
            self.planes.1 .0.add(i).write(d);
        }
    }

    unsafe fn written(&mut self) {
        // SAFETY: as for `ProjectionFilm::written`.
        unsafe {
            self.rgba.set_len(4 * self.n);
            self.depth.set_len(self.n);
        }
    }
}

/// The tasks of a render: pieces of bands of tile rows, `(ty, tiles tx0..tx1)`. A band is cut
/// into pieces only when there are too few bands to keep every worker busy to the end.
fn pieces(tiles_x: usize, tiles_y: usize, workers: usize) -> Vec<(usize, usize, usize)> {
    let cuts = (4 * workers).div_ceil(tiles_y).clamp(1, tiles_x);
    (0..tiles_y)
        .flat_map(|ty| (0..cuts).map(move |k| (ty, k * tiles_x / cuts, (k + 1) * tiles_x / cuts)))
        .filter(|&(_, a, b)| a < b)
        .collect()
}

/// Render every pixel of `pass` through `integrator` into a new film; an error when the film
/// cannot be allocated or the render was cancelled.
pub(crate) fn drive<I, F>(integrator: &I, pass: &Pass<'_>) -> Result<F>
where
    I: Integrator,
    F: Film<Pixel = I::Pixel>,
{
    let camera = pass.camera;
    let (w, h) = (camera.width, camera.height);
    let (tiles_x, tiles_y) = (w.div_ceil(TILE), h.div_ceil(TILE));
    let miss = integrator.miss();
    let mut film = F::new(w, h)?;
    let cancelled = || pass.cancel.is_some_and(Cancel::is_cancelled);
    let mut tasks = pieces(tiles_x, tiles_y, rayon::current_num_threads());
    let footprints = match pass.skip {
        Skip::Nothing => None,
        Skip::FirstHits(fp) | Skip::Tiles(fp) => Some(fp),
    };
    if let Some(fp) = footprints {
        let weight = |&(ty, a, b): &(usize, usize, usize)| {
            (a..b).map(|tx| fp.weight(ty * tiles_x + tx)).sum::<usize>()
        };
        // Heaviest first; ties in image order, for a fixed order.
        tasks.sort_by_cached_key(|t| (std::cmp::Reverse(weight(t)), *t));
    }
    let t_max = |row: usize, col: usize| {
        pass.far.map_or(f64::INFINITY, |f| {
            let t = f[row * w + col];
            if t.is_nan() {
                f64::INFINITY
            } else {
                t as f64
            }
        })
    };
    let film_ref = &film;
    // Every pixel of a task's tiles is put by that task only: first the miss value, then its
    // ray's pixel where it has one (an object-order tile puts each pixel once). The tasks
    // cover the image once.
    let put = |i: usize, p: I::Pixel| {
        // SAFETY: `i` is a pixel of the current task's tiles (rows `r0..`, columns `c0..` of
        // the image), which no other task holds; the task runs on one thread.
        unsafe { film_ref.put(i, p) }
    };
    tasks
        .into_par_iter()
        .with_max_len(1)
        .for_each(|(ty, tx0, tx1)| {
            let mut scratch = I::Scratch::default();
            let mut rays: Vec<Ray> = Vec::with_capacity(TILE * TILE);
            let mut out: Vec<I::Pixel> = Vec::new();
            // The image index of each of the tile's pixels, in the tile's row-major order.
            let mut at: Vec<usize> = Vec::with_capacity(TILE * TILE);
            let r0 = ty * TILE;
            let rows = (r0 + TILE).min(h) - r0;
            for tx in tx0..tx1 {
                // A cancelled render leaves its film unwritten; it is dropped below.
                if cancelled() {
                    return;
                }
                let t = ty * tiles_x + tx;
                let c0 = tx * TILE;
                let cols = (c0 + TILE).min(w) - c0;
                at.clear();
                at.extend(
                    (r0..r0 + rows).flat_map(|row| (c0..c0 + cols).map(move |c| row * w + c)),
                );
                // An object-order tile sets every pixel itself.
                if !matches!(pass.skip, Skip::Tiles(_)) {
                    for &i in &at {
                        put(i, miss);
                    }
                }
                // No listed block's footprint meets the tile: every ray misses what is left.
                if let Skip::FirstHits(fp) = pass.skip {
                    if fp.misses(t) {
                        continue;
                    }
                }
                rays.clear();
                for row in r0..r0 + rows {
                    for col in c0..c0 + cols {
                        let s = sample_offset(pass.jitter, row * w + col);
                        let hit = pass.setup.span(camera, row, col, s, t_max(row, col));
                        rays.push(Ray {
                            span: hit.map(|(span, _)| span),
                            chord: hit.map_or(0.0, |(_, c)| c),
                            col: col - c0,
                            entered: false,
                        });
                    }
                }
                match pass.skip {
                    Skip::Tiles(fp) => {
                        out.clear();
                        out.resize(rays.len(), miss);
                        integrator.tile(fp, t, (r0, c0), cols, &rays, &mut scratch, &mut out);
                        for (&i, &p) in at.iter().zip(&out) {
                            put(i, p);
                        }
                    }
                    Skip::FirstHits(fp) => {
                        let spans: Vec<Option<Span>> = rays.iter().map(|r| r.span).collect();
                        let first =
                            fp.first_hits(t, (r0, c0), cols, &spans, pass.offset, pass.vector);
                        integrator.begin_tile(&mut scratch);
                        for (i, (ray, first)) in rays.iter_mut().zip(first).enumerate() {
                            // Samples before the first hit lie in blocks the integrator leaves
                            // out anyway; a ray with none after it keeps the miss value.
                            let Some(span) = ray.span.filter(|s| first < s.j1) else {
                                continue;
                            };
                            ray.span = Some(Span {
                                j0: first.max(span.j0),
                                ..span
                            });
                            ray.entered = true;
                            put(at[i], integrator.ray(ray, &mut scratch));
                        }
                    }
                    Skip::Nothing => {
                        integrator.begin_tile(&mut scratch);
                        for (i, ray) in rays.iter().enumerate() {
                            put(at[i], integrator.ray(ray, &mut scratch));
                        }
                    }
                }
            }
        });
    if cancelled() {
        return Err(Error::Cancelled);
    }
    // SAFETY: the tasks cover every pixel and each put all of its own (none returned early:
    // only a cancel makes them, and it is never unset); `for_each` returned, so none runs any
    // more (a panic in one propagates before this point).
    unsafe { film.written() };
    Ok(film)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tasks cover every tile once, for any image and worker count.
    #[test]
    fn pieces_cover_every_tile_once() {
        for (tx, ty) in [(1, 1), (4, 4), (32, 32), (3, 1), (1, 7), (2, 20)] {
            for workers in [1, 2, 3, 8] {
                let mut seen = vec![0; tx * ty];
                for (y, a, b) in pieces(tx, ty, workers) {
                    for x in a..b {
                        seen[y * tx + x] += 1;
                    }
                }
                assert!(
                    seen.iter().all(|&n| n == 1),
                    "{tx}x{ty}, {workers}: {seen:?}"
                );
                assert!(pieces(tx, ty, workers).len() >= (4 * workers).min(tx * ty));
            }
        }
    }
}
