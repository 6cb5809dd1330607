//! Several volumes sampled at the same ray positions (layers): label maps, channels,
//! overlays.
//!
//! The driver walks the rays through the first layer's grid; each sample's index position is
//! carried into every other layer's grid by one affine map (base index -> world -> layer
//! index), so layers on different grids are read at the same world points and no volume is
//! resampled as a whole. A position outside a layer's box is transparent for that layer.
//!
//! Blends:
//! - [`Blend::Over`]: the layers' samples fused into one (opacities combine as independent
//!   layers, `1 - prod(1 - a_i)`, colours weighted by opacity), composited front to back: a
//!   map over anatomy, labels in a CT, with correct depth wherever they overlap.
//! - [`Blend::Additive`]: each layer composited on its own accumulator along the ray, the
//!   colours summed at the end (microscopy's channel blend): the sum of the single renders.
//! - [`Blend::Max`]: each layer's maximum along the ray, coloured by its function and summed.
//! - [`Blend::Color`]: a colour volume (RGB or RGBA, one layer per component): each sample's
//!   colour from the red, green and blue layers, its opacity from the fourth.
//!
//! A label layer may be drawn as shaded surfaces (under `over`): a ray meets a label where the
//! trilinear interpolation of that label's indicator (1 in its voxels, 0 elsewhere) reaches
//! one half, and is shaded by the gradient of the indicator smoothed over about three voxels
//! there: the smoothed boundary of the label, not its voxel faces.

mod clear;
mod field;

pub(crate) use clear::Clear;
pub(crate) use field::{AnySampler, LayerField};

use clear::READ_RUN_BLOCKS;
use field::Walk;

use crate::render::integrate::field::normal;
use crate::render::integrate::{ColorPixel, Integrator, Ray};
use crate::render::lighting::Lights;
use crate::render::transfer::StepTable;
use crate::sampling::Interpolation;

/// Most layers one render takes.
pub const MAX_LAYERS: usize = 8;

/// How the layers' samples combine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Blend {
    /// Fused samples, composited front to back.
    Over,
    /// Per-layer composites, summed.
    Additive,
    /// Per-layer maxima, coloured and summed.
    Max,
    /// A colour volume: layers 0, 1 and 2 give a sample's red, green and blue (each the
    /// matching channel of its function's straight colour), layer 3 its opacity (or, for
    /// three layers, the largest of theirs); composited front to back.
    Color,
}

/// The layers' integrator.
pub(crate) struct Layers<'a> {
    pub layers: Vec<LayerField<'a>>,
    pub blend: Blend,
    /// Rays stop once this opacity is reached (over, and additive once every layer has).
    pub early_stop: f32,
    /// The shading of label surfaces.
    pub lights: Lights,
    /// Bit `i`: layer `i` is read trilinearly on the first layer's grid, placed alike (the
    /// channels of one image), so its samples lie in the first layer's cells at the same
    /// fractions, found once per sample for them all (the max blend).
    pub same_grid: u32,
    /// The max blend gives each ray's raw maximum of its one layer and that sample's depth,
    /// `([max, 0, 0, 0], t)` (`-inf` where it has none), uncoloured: a brick's part of a
    /// maximum, folded with the other bricks' before [`colour_maxima`] colours it.
    pub raw_max: bool,
}

/// Most read layers whose samples [`Layers::chunk`] takes eight at a time.
const CHUNK_LAYERS: usize = 4;

/// The colours of up to eight samples of the read layers (see [`Layers::chunk`]).
#[derive(Default)]
struct Chunk {
    /// Per read layer, in order: straight colour and opacity, `[channel][lane]`.
    colours: [[[f32; 8]; 4]; CHUNK_LAYERS],
    /// Which layer each entry is.
    layers: [usize; CHUNK_LAYERS],
    n: usize,
}

/// Front-to-back accumulation of one composite.
#[derive(Clone, Copy, Default)]
struct Acc {
    rgb: [f32; 3],
    alpha: f32,
}

impl Acc {
    #[inline]
    fn add(&mut self, rgb: [f32; 3], a: f32) {
        let w = 1.0 - self.alpha;
        for (c, x) in self.rgb.iter_mut().zip(rgb) {
            *c += w * x;
        }
        self.alpha += w * a;
    }
}

impl Layers<'_> {
    /// Every layer's sample positions along the ray of `span`.
    fn walks(&self, span: &crate::render::span::Span) -> [Walk; MAX_LAYERS] {
        let mut w = [Walk::default(); MAX_LAYERS];
        for (w, l) in w.iter_mut().zip(&self.layers) {
            *w = l.walk(span);
        }
        w
    }

    /// Sample `j` of every layer but those in `skip` (surfaces already met, composites
    /// done): `Ok` with the layers to read there (bit `i` for layer `i`, its position in
    /// `at[i]`) and the last sample of the run from `j` over which the others stay idle and
    /// the read ones stay in their blocks (see [`Self::run`]); `Err(k)` when none has
    /// anything to add from `j` to sample `k`.
    #[inline]
    fn plan(
        &self,
        walks: &[Walk; MAX_LAYERS],
        j: i64,
        skip: u32,
        at: &mut [[f32; 3]; MAX_LAYERS],
    ) -> Result<(u32, i64), i64> {
        let (mut until, mut read) = (i64::MAX, 0u32);
        for (i, (l, w)) in self.layers.iter().zip(walks).enumerate() {
            if skip & (1 << i) != 0 {
                continue;
            }
            match l.step(w, j) {
                Ok(q) => {
                    at[i] = q;
                    read |= 1 << i;
                    if let Some(clear) = &l.clear {
                        // A surface is met within a block or two of where it is read.
                        let blocks = if l.surface { 1 } else { READ_RUN_BLOCKS };
                        until = until.min(clear.last_alike(w, j, clear.block(q), blocks));
                    }
                }
                Err(k) => until = until.min(k),
            }
        }
        if read != 0 {
            Ok((read, until))
        } else {
            Err(until)
        }
    }

    /// The positions of sample `j` of the layers in `read`, within a run that [`Self::plan`]
    /// started at `start` (whose positions `at` holds): those outside their box leave `read`.
    /// Within the run no other layer has anything to add, and every read layer stays in the
    /// block it was in at `start` (or, where rounding puts a sample over the block's edge, in
    /// a transparent one, whose sample adds nothing), so only the box is checked.
    #[inline(always)]
    fn run(
        &self,
        walks: &[Walk; MAX_LAYERS],
        j: i64,
        start: i64,
        read: u32,
        at: &mut [[f32; 3]; MAX_LAYERS],
    ) -> u32 {
        if j == start {
            return read;
        }
        let mut kept = read;
        for (i, (l, w)) in self.layers.iter().zip(walks).enumerate() {
            if read & (1 << i) == 0 {
                continue;
            }
            let q = w.pos(j);
            if l.inside(q) {
                at[i] = q;
            } else {
                kept &= !(1 << i);
            }
        }
        kept
    }

    /// The colours (straight, and opacity per step) of samples `j .. j + m` of every layer in
    /// `read` into `chunk`, when the vector kernels may take them all: `m` (up to eight) runs
    /// to the end of the run of [`Self::plan`] that holds `j` (`end`) or of the span, every
    /// read layer is a vector one and lies inside its box there. Returns `m`, or 0 where the
    /// samples are to be taken one by one. Equal lane by lane to [`LayerField::value_at`] and
    /// the table's lookup (a NaN is transparent either way).
    #[inline(always)]
    fn chunk(
        &self,
        walks: &[Walk; MAX_LAYERS],
        span: &crate::render::span::Span,
        read: u32,
        j: i64,
        end: i64,
        chunk: &mut Chunk,
    ) -> usize {
        #[cfg(all(target_arch = "x86_64", feature = "simd"))]
        {
            let m = (end + 1).min(span.j1).saturating_sub(j).min(8);
            if m < 3 || read.count_ones() as usize > CHUNK_LAYERS {
                return 0;
            }
            let last = j + m - 1;
            chunk.n = 0;
            let mut bits = read;
            while bits != 0 {
                let i = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let l = &self.layers[i];
                if !l.vector || !l.inside(walks[i].pos(last)) {
                    return 0;
                }
                let mut v = [0f32; 8];
                // SAFETY: `vector` is set only where AVX2 is available, the kernels may read
                // the grid and the layer is a whole volume (zero offset).
                if !unsafe { l.sampler.trilinear8(&walks[i], j, last, &mut v) } {
                    return 0;
                }
                // SAFETY: as above (AVX2).
                chunk.colours[chunk.n] =
                    unsafe { crate::render::integrate::dvr::lanes::lookup8(&l.table, &v) };
                chunk.layers[chunk.n] = i;
                chunk.n += 1;
            }
            m as usize
        }
        #[cfg(not(all(target_arch = "x86_64", feature = "simd")))]
        {
            let _ = (walks, span, read, j, end, chunk);
            0
        }
    }

    fn over(&self, span: &crate::render::span::Span) -> ColorPixel {
        let (mut acc, mut depth) = (Acc::default(), f32::NAN);
        let walks = self.walks(span);
        let mut at = [[0f32; 3]; MAX_LAYERS];
        // Surface layers already met (each shows its first surface only).
        let mut met = 0u32;
        let mut chunk = Chunk::default();
        let (mut j, mut start, mut end, mut busy) = (span.j0 - 1, 0, -1, 0u32);
        while j + 1 < span.j1 {
            j += 1;
            if j > end {
                // Where no layer has anything to add, on to the first sample where one may.
                match self.plan(&walks, j, met, &mut at) {
                    Ok((read, until)) => (start, end, busy) = (j, until, read),
                    Err(k) => {
                        j = k.min(span.j1 - 1);
                        continue;
                    }
                }
            }
            let read = self.run(&walks, j, start, busy & !met, &mut at);
            let m = self.chunk(&walks, span, read, j, end, &mut chunk);
            if m > 0 {
                // As below, lane by lane (the read layers in order).
                let mut stopped = false;
                for lane in 0..m {
                    let (mut rgb, mut sum, mut keep) = ([0f32; 3], 0f32, 1f32);
                    for c in &chunk.colours[..chunk.n] {
                        let a0 = c[3][lane];
                        if a0 > 0.0 {
                            for k in 0..3 {
                                rgb[k] += c[k][lane] * a0;
                            }
                            sum += a0;
                            keep *= 1.0 - a0;
                        }
                    }
                    if sum <= 0.0 {
                        continue;
                    }
                    let a = 1.0 - keep;
                    acc.add(rgb.map(|x| x * a / sum), a);
                    if depth.is_nan() && acc.alpha >= 0.5 {
                        depth = span.t(j + lane as i64) as f32;
                    }
                    if acc.alpha >= self.early_stop {
                        stopped = true;
                        break;
                    }
                }
                if stopped {
                    break;
                }
                j += m as i64 - 1;
                continue;
            }
            let (mut rgb, mut sum, mut keep) = ([0f32; 3], 0f32, 1f32);
            for (i, (l, &q)) in self.layers.iter().zip(&at).enumerate() {
                if read & (1 << i) == 0 {
                    continue;
                }
                if l.surface {
                    let v = l.sampler.sample(q, Interpolation::Nearest);
                    if l.visible.as_ref().is_some_and(|vis| !vis[v as usize]) {
                        continue;
                    }
                    let c = l.base.lookup(v);
                    if c[3] <= 0.0 || c[3].is_nan() || l.indicator(q, v) < 0.5 {
                        continue;
                    }
                    met |= 1 << i;
                    let lit = self
                        .lights
                        .color([c[0], c[1], c[2]], normal(l.indicator_gradient(q, v)));
                    for k in 0..3 {
                        rgb[k] += lit[k] * c[3];
                    }
                    sum += c[3];
                    keep *= 1.0 - c[3];
                    continue;
                }
                let Some(v) = l.value_at(q) else { continue };
                let c = l.table.lookup(v);
                if c[3] > 0.0 {
                    for k in 0..3 {
                        rgb[k] += c[k] * c[3];
                    }
                    sum += c[3];
                    keep *= 1.0 - c[3];
                }
            }
            if sum <= 0.0 {
                continue;
            }
            let a = 1.0 - keep;
            acc.add(rgb.map(|x| x * a / sum), a);
            if depth.is_nan() && acc.alpha >= 0.5 {
                depth = span.t(j) as f32;
            }
            if acc.alpha >= self.early_stop {
                break;
            }
        }
        let [r, g, b] = acc.rgb;
        ([r, g, b, acc.alpha], depth)
    }

    fn additive(&self, span: &crate::render::span::Span) -> ColorPixel {
        let mut accs = [Acc::default(); MAX_LAYERS];
        let mut depth = f32::NAN;
        let walks = self.walks(span);
        let mut at = [[0f32; 3]; MAX_LAYERS];
        // Layers whose own composite reached the early stop.
        let mut done = 0u32;
        let mut chunk = Chunk::default();
        let all = (1u32 << self.layers.len()) - 1;
        let (mut j, mut start, mut end, mut busy) = (span.j0 - 1, 0, -1, 0u32);
        while j + 1 < span.j1 && done != all {
            j += 1;
            if j > end {
                match self.plan(&walks, j, done, &mut at) {
                    Ok((read, until)) => (start, end, busy) = (j, until, read),
                    Err(k) => {
                        j = k.min(span.j1 - 1);
                        continue;
                    }
                }
            }
            let read = self.run(&walks, j, start, busy & !done, &mut at);
            let m = self.chunk(&walks, span, read, j, end, &mut chunk);
            if m > 0 {
                // As below, lane by lane.
                for lane in 0..m {
                    for (&i, c) in chunk.layers.iter().zip(&chunk.colours).take(chunk.n) {
                        if done & (1 << i) != 0 {
                            continue;
                        }
                        let a = c[3][lane];
                        if a > 0.0 {
                            let acc = &mut accs[i];
                            acc.add([c[0][lane] * a, c[1][lane] * a, c[2][lane] * a], a);
                            if depth.is_nan() && acc.alpha >= 0.5 {
                                depth = span.t(j + lane as i64) as f32;
                            }
                            if acc.alpha >= self.early_stop {
                                done |= 1 << i;
                            }
                        }
                    }
                }
                j += m as i64 - 1;
                continue;
            }
            for (i, ((l, acc), &q)) in self.layers.iter().zip(accs.iter_mut()).zip(&at).enumerate()
            {
                if read & (1 << i) == 0 {
                    continue;
                }
                let Some(v) = l.value_at(q) else {
                    continue;
                };
                let c = l.table.lookup(v);
                if c[3] > 0.0 {
                    acc.add([c[0] * c[3], c[1] * c[3], c[2] * c[3]], c[3]);
                    if depth.is_nan() && acc.alpha >= 0.5 {
                        depth = span.t(j) as f32;
                    }
                    if acc.alpha >= self.early_stop {
                        done |= 1 << i;
                    }
                }
            }
        }
        sum_of(&accs[..self.layers.len()], depth)
    }

    fn color(&self, span: &crate::render::span::Span) -> ColorPixel {
        let (mut acc, mut depth) = (Acc::default(), f32::NAN);
        let walks = self.walks(span);
        let n = self.layers.len();
        for j in span.j0..span.j1 {
            let mut c = [[0f32; 4]; 4];
            let mut seen = true;
            for ((l, w), c) in self.layers.iter().zip(&walks).zip(c.iter_mut()) {
                match l.value(w, j) {
                    Some(v) => *c = l.table.lookup(v),
                    None => seen = false,
                }
            }
            // A component outside its box or NaN: no colour there.
            if !seen {
                continue;
            }
            let a = if n == 4 {
                c[3][3]
            } else {
                c[0][3].max(c[1][3]).max(c[2][3])
            };
            if a <= 0.0 {
                continue;
            }
            acc.add([c[0][0] * a, c[1][1] * a, c[2][2] * a], a);
            if depth.is_nan() && acc.alpha >= 0.5 {
                depth = span.t(j) as f32;
            }
            if acc.alpha >= self.early_stop {
                break;
            }
        }
        let [r, g, b] = acc.rgb;
        ([r, g, b, acc.alpha], depth)
    }

    /// Samples `j .. j + m` (up to eight, to the span's end) of every layer into the maxima
    /// `best`, in order, when the vector kernels may take them all (every layer a vector one
    /// and inside its box at both ends, so between them); returns `m`, or 0 where they are to
    /// be taken one by one. The same maxima and depths as one by one.
    #[inline(always)]
    fn maxima8(
        &self,
        walks: &[Walk; MAX_LAYERS],
        span: &crate::render::span::Span,
        j: i64,
        best: &mut [(f32, f32); MAX_LAYERS],
    ) -> usize {
        #[cfg(all(target_arch = "x86_64", feature = "simd"))]
        {
            let m = (span.j1 - j).min(8);
            if m < 3 {
                return 0;
            }
            let last = j + m - 1;
            let mut values = [[0f32; 8]; MAX_LAYERS];
            for ((l, w), v) in self.layers.iter().zip(walks).zip(values.iter_mut()) {
                if !l.vector || !l.inside(w.pos(j)) || !l.inside(w.pos(last)) {
                    return 0;
                }
                // SAFETY: `vector` is set only where AVX2 is available, the kernels may read
                // the grid and the layer is a whole volume (zero offset).
                if !unsafe { l.sampler.trilinear8(w, j, last, v) } {
                    return 0;
                }
            }
            let n = self.layers.len();
            for lane in 0..m as usize {
                for (b, v) in best.iter_mut().zip(&values).take(n) {
                    // A NaN is never above the maximum.
                    if v[lane] > b.0 {
                        *b = (v[lane], span.t(j + lane as i64) as f32);
                    }
                }
            }
            m as usize
        }
        #[cfg(not(all(target_arch = "x86_64", feature = "simd")))]
        {
            let _ = (walks, span, j, best);
            0
        }
    }

    fn max(&self, span: &crate::render::span::Span) -> ColorPixel {
        let mut best = [(f32::NEG_INFINITY, f32::NAN); MAX_LAYERS];
        let walks = self.walks(span);
        let first = &self.layers[0];
        let mut j = span.j0;
        while j < span.j1 {
            let m = self.maxima8(&walks, span, j, &mut best);
            if m > 0 {
                j += m as i64;
                continue;
            }
            // The first layer's cell at sample `j` (None outside its box), once.
            let mut cell = None;
            for (i, ((l, b), w)) in self
                .layers
                .iter()
                .zip(best.iter_mut())
                .zip(&walks)
                .enumerate()
            {
                let v = if self.same_grid & (1 << i) != 0 {
                    let c = *cell.get_or_insert_with(|| {
                        first.at(&walks[0], j).map(|q| first.sampler.locate(q))
                    });
                    c.map(|(base, f)| l.sampler.trilinear_in(base, f))
                        .filter(|v| !v.is_nan())
                } else {
                    l.value(w, j)
                };
                if let Some(v) = v {
                    if v > b.0 {
                        *b = (v, span.t(j) as f32);
                    }
                }
            }
            j += 1;
        }
        if self.raw_max {
            let (v, t) = best[0];
            return ([v, 0.0, 0.0, 0.0], t);
        }
        let tables: [&StepTable; MAX_LAYERS] =
            std::array::from_fn(|i| &self.layers[i.min(self.layers.len() - 1)].base);
        colour_maxima(&tables[..self.layers.len()], &best[..self.layers.len()])
    }
}

/// The max blend's pixel from each layer's maximum along the ray and its depth (`-inf` where
/// the layer has none): each maximum coloured by its layer's function per reference step,
/// summed; the depth is the nearest of the coloured ones.
pub(crate) fn colour_maxima(tables: &[&StepTable], best: &[(f32, f32)]) -> ColorPixel {
    let mut accs = [Acc::default(); MAX_LAYERS];
    let mut depth = f32::NAN;
    for ((table, &(v, t)), acc) in tables.iter().zip(best).zip(accs.iter_mut()) {
        if v > f32::NEG_INFINITY {
            let c = table.lookup(v);
            *acc = Acc {
                rgb: [c[0] * c[3], c[1] * c[3], c[2] * c[3]],
                alpha: c[3],
            };
            if c[3] > 0.0 && (depth.is_nan() || t < depth) {
                depth = t;
            }
        }
    }
    sum_of(&accs[..tables.len()], depth)
}

/// The sum of premultiplied composites: colours added, opacities combined as independent
/// layers.
fn sum_of(accs: &[Acc], depth: f32) -> ColorPixel {
    let (mut rgba, mut keep) = ([0f32; 4], 1f32);
    for a in accs {
        for k in 0..3 {
            rgba[k] += a.rgb[k];
        }
        keep *= 1.0 - a.alpha;
    }
    rgba[3] = 1.0 - keep;
    (rgba, depth)
}

impl Integrator for Layers<'_> {
    type Pixel = ColorPixel;
    type Scratch = ();

    fn miss(&self) -> ColorPixel {
        match self.raw_max {
            true => ([f32::NEG_INFINITY, 0.0, 0.0, 0.0], f32::NAN),
            false => ([0.0; 4], f32::NAN),
        }
    }

    fn ray(&self, ray: &Ray, _scratch: &mut ()) -> ColorPixel {
        let Some(span) = &ray.span else {
            return self.miss();
        };
        match self.blend {
            Blend::Over => self.over(span),
            Blend::Additive => self.additive(span),
            Blend::Color => self.color(span),
            Blend::Max => self.max(span),
        }
    }
}
