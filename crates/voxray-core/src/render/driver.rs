//! The one tile driver: every render's pixels in 16 x 16 tiles, a band of tile rows per task on
//! the rayon pool, each pixel's ray set up in index space ([`Setup::span`]) and handed to the
//! mode's integrator ([`Integrator`]), the result written in place into the image ([`Film`]).
//!
//! Footprints ([`Footprints`]) let the driver skip work: a tile that no listed block's
//! footprint meets is left at the miss value, and with first hits each ray starts at its first
//! sample in a visible block. An integrator that takes whole tiles in object order
//! ([`Integrator::by_tiles`]) gets the tile's rays at once.
//!
//! Every pixel is a pure function of its inputs (its jitter comes from a hash of the seed and
//! the pixel index; scratch state runs in a tile's own order), so the image is the same
//! whatever the thread count or the order bands run. Bands go heaviest first when the
//! footprints say where the work is: the work sits in the bands the volume's middle projects
//! to, and a heavy band taken last leaves the other workers idle. One task per band, so that a
//! worker that runs dry steals a band, not half the image.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use crate::camera::ResolvedCamera;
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
}

/// An image being written: planes of values allocated up front, filled band by band.
pub(crate) trait Film {
    /// What one pixel holds.
    type Pixel: Copy;
    /// One band of rows, written by one task.
    type Band<'b>: Band<Pixel = Self::Pixel>
    where
        Self: 'b;
    /// The bands of `rows` image rows, top first.
    fn bands(&mut self, rows: usize) -> Vec<Self::Band<'_>>;
    /// Mark every plane written.
    ///
    /// # Safety
    /// Every band [`Self::bands`] handed out must have been [`Band::fill`]ed.
    unsafe fn written(&mut self);
}

/// A band of an image's rows.
pub(crate) trait Band: Send {
    /// What one pixel holds.
    type Pixel;
    /// Set every pixel of the band (before any [`Self::put`]).
    fn fill(&mut self, p: Self::Pixel);
    /// Set pixel `i` of the band (row-major over its rows).
    fn put(&mut self, i: usize, p: Self::Pixel);
}

/// `n` slots of `v`'s spare capacity, for a plane written band by band.
fn plane<V>(v: &mut Vec<V>, n: usize) -> &mut [MaybeUninit<V>] {
    v.clear();
    v.reserve_exact(n);
    &mut v.spare_capacity_mut()[..n]
}

fn fill<V: Copy>(slots: &mut [MaybeUninit<V>], v: V) {
    for x in slots {
        x.write(v);
    }
}

/// A projection's image: per pixel the value, the depth of the extreme and the chord.
pub(crate) struct ProjectionFilm {
    pub width: usize,
    pub height: usize,
    pub value: Vec<f64>,
    pub depth: Vec<f32>,
    pub chord: Vec<f32>,
}

impl ProjectionFilm {
    pub(crate) fn new(width: usize, height: usize) -> Self {
        ProjectionFilm {
            width,
            height,
            value: Vec::new(),
            depth: Vec::new(),
            chord: Vec::new(),
        }
    }
}

pub(crate) struct ProjectionBand<'b> {
    value: &'b mut [MaybeUninit<f64>],
    depth: &'b mut [MaybeUninit<f32>],
    chord: &'b mut [MaybeUninit<f32>],
}

impl Band for ProjectionBand<'_> {
    type Pixel = ProjectionPixel;

    fn fill(&mut self, (v, d, c): ProjectionPixel) {
        fill(self.value, v);
        fill(self.depth, d);
        fill(self.chord, c);
    }

    #[inline]
    fn put(&mut self, i: usize, (v, d, c): ProjectionPixel) {
        self.value[i].write(v);
        self.depth[i].write(d);
        self.chord[i].write(c);
    }
}

impl Film for ProjectionFilm {
    type Pixel = ProjectionPixel;
    type Band<'b> = ProjectionBand<'b>;

    fn bands(&mut self, rows: usize) -> Vec<ProjectionBand<'_>> {
        let (n, band) = (self.width * self.height, self.width * rows);
        let value = plane(&mut self.value, n).chunks_mut(band);
        let depth = plane(&mut self.depth, n).chunks_mut(band);
        let chord = plane(&mut self.chord, n).chunks_mut(band);
        value
            .zip(depth)
            .zip(chord)
            .map(|((value, depth), chord)| ProjectionBand {
                value,
                depth,
                chord,
            })
            .collect()
    }

    unsafe fn written(&mut self) {
        let n = self.width * self.height;
        // SAFETY: the caller filled every band, which together cover the first `n` slots of
        // each plane's spare capacity (reserved in `bands`).
        unsafe {
            self.value.set_len(n);
            self.depth.set_len(n);
            self.chord.set_len(n);
        }
    }
}

/// A colour image: premultiplied RGBA and depth.
pub(crate) struct ColorFilm {
    pub width: usize,
    pub height: usize,
    pub rgba: Vec<f32>,
    pub depth: Vec<f32>,
}

impl ColorFilm {
    pub(crate) fn new(width: usize, height: usize) -> Self {
        ColorFilm {
            width,
            height,
            rgba: Vec::new(),
            depth: Vec::new(),
        }
    }
}

pub(crate) struct ColorBand<'b> {
    rgba: &'b mut [MaybeUninit<f32>],
    depth: &'b mut [MaybeUninit<f32>],
}

impl Band for ColorBand<'_> {
    type Pixel = ColorPixel;

    fn fill(&mut self, (c, d): ColorPixel) {
        for px in self.rgba.chunks_exact_mut(4) {
            for (x, v) in px.iter_mut().zip(c) {
                x.write(v);
            }
        }
        fill(self.depth, d);
    }

    #[inline]
    fn put(&mut self, i: usize, (c, d): ColorPixel) {
        for (x, v) in self.rgba[i * 4..i * 4 + 4].iter_mut().zip(c) {
            x.write(v);
        }
        self.depth[i].write(d);
    }
}

impl Film for ColorFilm {
    type Pixel = ColorPixel;
    type Band<'b> = ColorBand<'b>;

    fn bands(&mut self, rows: usize) -> Vec<ColorBand<'_>> {
        let (n, band) = (self.width * self.height, self.width * rows);
        let rgba = plane(&mut self.rgba, n * 4).chunks_mut(band * 4);
        let depth = plane(&mut self.depth, n).chunks_mut(band);
        rgba.zip(depth)
            .map(|(rgba, depth)| ColorBand { rgba, depth })
            .collect()
    }

    unsafe fn written(&mut self) {
        let n = self.width * self.height;
        // SAFETY: as for `ProjectionFilm::written`.
        unsafe {
            self.rgba.set_len(n * 4);
            self.depth.set_len(n);
        }
    }
}

/// Render every pixel of `pass` through `integrator` into `film`.
pub(crate) fn drive<I, F>(integrator: &I, pass: &Pass<'_>, film: &mut F)
where
    I: Integrator,
    F: Film<Pixel = I::Pixel>,
{
    let camera = pass.camera;
    let (w, h) = (camera.width, camera.height);
    let tiles_x = w.div_ceil(TILE);
    let miss = integrator.miss();
    let mut bands: Vec<(usize, F::Band<'_>)> = film.bands(TILE).into_iter().enumerate().collect();
    let footprints = match pass.skip {
        Skip::Nothing => None,
        Skip::FirstHits(fp) | Skip::Tiles(fp) => Some(fp),
    };
    if let Some(fp) = footprints {
        let weight = |ty: usize| {
            (0..tiles_x)
                .map(|tx| fp.weight(ty * tiles_x + tx))
                .sum::<usize>()
        };
        // Heaviest first; ties by band, for a fixed order.
        bands.sort_by_cached_key(|(ty, _)| (std::cmp::Reverse(weight(*ty)), *ty));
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
    bands
        .into_par_iter()
        .with_max_len(1)
        .for_each(|(ty, mut band)| {
            band.fill(miss);
            let mut scratch = I::Scratch::default();
            let mut rays: Vec<Ray> = Vec::with_capacity(TILE * TILE);
            let mut out: Vec<I::Pixel> = Vec::new();
            let r0 = ty * TILE;
            for tx in 0..tiles_x {
                let t = ty * tiles_x + tx;
                // No listed block's footprint meets the tile: every ray misses what is left.
                if let Skip::FirstHits(fp) = pass.skip {
                    if fp.misses(t) {
                        continue;
                    }
                }
                let c0 = tx * TILE;
                let cols = (c0 + TILE).min(w) - c0;
                rays.clear();
                for row in r0..(r0 + TILE).min(h) {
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
                let at = |i: usize| (i / cols) * w + c0 + i % cols;
                match pass.skip {
                    Skip::Tiles(fp) => {
                        out.clear();
                        out.resize(rays.len(), miss);
                        integrator.tile(fp, t, (r0, c0), cols, &rays, &mut out);
                        for (i, &p) in out.iter().enumerate() {
                            band.put(at(i), p);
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
                            band.put(at(i), integrator.ray(ray, &mut scratch));
                        }
                    }
                    Skip::Nothing => {
                        integrator.begin_tile(&mut scratch);
                        for (i, ray) in rays.iter().enumerate() {
                            band.put(at(i), integrator.ray(ray, &mut scratch));
                        }
                    }
                }
            }
        });
    // SAFETY: every band was filled by its task above before anything else; a panic there
    // propagates out of `for_each` before this point.
    unsafe { film.written() };
}
