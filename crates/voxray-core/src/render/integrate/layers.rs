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
//!
//! A label layer may be drawn as shaded surfaces (under `over`): a ray meets a label where the
//! trilinear interpolation of that label's indicator (1 in its voxels, 0 elsewhere) reaches
//! one half, and is shaded by the gradient of the indicator smoothed over about three voxels
//! there: the smoothed boundary of the label, not its voxel faces.

use glam::{DMat3, DVec3, Mat3, Vec3};

use crate::render::integrate::field::normal;
use crate::render::integrate::{ColorPixel, Integrator, Ray};
use crate::render::lighting::Lights;
use crate::render::transfer::StepTable;
use crate::sampling::{Interpolation, Sampler};
use crate::volume::{AnyVolume, Geometry};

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
}

/// A sampler of any voxel type (a layer's grid).
pub(crate) enum AnySampler<'a> {
    U8(Sampler<'a, u8>),
    U16(Sampler<'a, u16>),
    I16(Sampler<'a, i16>),
    F32(Sampler<'a, f32>),
}

impl<'a> AnySampler<'a> {
    pub(crate) fn of(volume: &AnyVolume<'a>) -> Self {
        match volume {
            AnyVolume::U8(v) => AnySampler::U8(Sampler::new(&v.grid)),
            AnyVolume::U16(v) => AnySampler::U16(Sampler::new(&v.grid)),
            AnyVolume::I16(v) => AnySampler::I16(Sampler::new(&v.grid)),
            AnyVolume::F32(v) => AnySampler::F32(Sampler::new(&v.grid)),
        }
    }

    #[inline]
    fn sample(&self, p: [f32; 3], interpolation: Interpolation) -> f32 {
        match self {
            AnySampler::U8(s) => s.sample(p, interpolation),
            AnySampler::U16(s) => s.sample(p, interpolation),
            AnySampler::I16(s) => s.sample(p, interpolation),
            AnySampler::F32(s) => s.sample(p, interpolation),
        }
    }
}

/// One layer as the integrator reads it.
pub(crate) struct LayerField<'a> {
    pub sampler: AnySampler<'a>,
    pub interpolation: Interpolation,
    /// Base index position to this layer's index position: `linear * p + shift`.
    pub linear: DMat3,
    pub shift: DVec3,
    /// The layer's box in its index space, `[-0.5, n - 0.5]` per axis.
    pub hi: [f64; 3],
    /// Straight colour and the opacity of one sample of the render's step.
    pub table: StepTable,
    /// Straight colour and the opacity per reference step (the colour of a maximum).
    pub base: StepTable,
    /// Draw the layer's labels as shaded surfaces (nearest sampling, `over` only).
    pub surface: bool,
    /// Index-space differences to a world gradient.
    pub grad_to_world: Mat3,
}

impl<'a> LayerField<'a> {
    /// The map from `base`'s index space into that of `layer` (`layer_dims` voxels).
    pub(crate) fn map(base: &Geometry, layer: &Geometry) -> (DMat3, DVec3) {
        let to_world = base.index_to_world_linear();
        let from_world = layer.index_to_world_linear().inverse();
        let shift = from_world * (DVec3::from_array(base.origin) - DVec3::from_array(layer.origin));
        (from_world * to_world, shift)
    }

    /// The layer's index position of base index position `p`, or `None` outside its box.
    #[inline]
    fn at(&self, p: [f32; 3]) -> Option<[f32; 3]> {
        let q = self.linear * DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) + self.shift;
        let q = q.to_array();
        for c in 0..3 {
            if !(q[c] >= -0.5 && q[c] <= self.hi[c]) {
                return None;
            }
        }
        Some(q.map(|x| x as f32))
    }

    /// The layer's value at base index position `p`, or `None` outside its box (or NaN).
    #[inline]
    fn value(&self, p: [f32; 3]) -> Option<f32> {
        let v = self.sampler.sample(self.at(p)?, self.interpolation);
        (!v.is_nan()).then_some(v)
    }

    /// The trilinear interpolation at layer index position `q` of the indicator of `label`.
    fn indicator(&self, q: [f32; 3], label: f32) -> f32 {
        let top = self.hi.map(|h| (h - 0.5) as f32);
        let q = [0, 1, 2].map(|c| q[c].clamp(0.0, top[c]));
        let lo = q.map(f32::floor);
        let f = [0, 1, 2].map(|c| q[c] - lo[c]);
        let mut sum = 0.0;
        for corner in 0..8 {
            let pick = |c: usize| (corner >> c) & 1 == 1;
            let at = [0, 1, 2].map(|c| (lo[c] + pick(c) as u8 as f32).min(top[c]));
            if self.sampler.sample(at, Interpolation::Nearest) == label {
                let w: f32 = (0..3)
                    .map(|c| if pick(c) { f[c] } else { 1.0 - f[c] })
                    .product();
                sum += w;
            }
        }
        sum
    }

    /// The world gradient of `label`'s smoothed indicator at layer index position `q`: central
    /// differences 1.5 voxels either side of `q`, each averaged over a 3 x 3 patch across the
    /// axis (binomial weights 1, 2, 1): the boundary smoothed over about three voxels, so that
    /// the terraces of a voxelised surface do not show in its shading.
    fn indicator_gradient(&self, q: [f32; 3], label: f32) -> Vec3 {
        const W: [f32; 3] = [1.0, 2.0, 1.0];
        let d = Vec3::from_array([0, 1, 2].map(|k| {
            let (u, v) = ((k + 1) % 3, (k + 2) % 3);
            let mut sum = 0.0;
            for (a, wa) in W.iter().enumerate() {
                for (b, wb) in W.iter().enumerate() {
                    let (mut hi, mut lo) = (q, q);
                    for p in [&mut hi, &mut lo] {
                        p[u] += a as f32 - 1.0;
                        p[v] += b as f32 - 1.0;
                    }
                    hi[k] += 1.5;
                    lo[k] -= 1.5;
                    sum += wa * wb * (self.indicator(hi, label) - self.indicator(lo, label));
                }
            }
            sum / (16.0 * 3.0)
        }));
        self.grad_to_world * d
    }
}

/// The layers' integrator.
pub(crate) struct Layers<'a> {
    pub layers: Vec<LayerField<'a>>,
    pub blend: Blend,
    /// Rays stop once this opacity is reached (over, and additive once every layer has).
    pub early_stop: f32,
    /// The shading of label surfaces.
    pub lights: Lights,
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
    fn over(&self, span: &crate::render::span::Span) -> ColorPixel {
        let (mut acc, mut depth) = (Acc::default(), f32::NAN);
        // Surface layers already met (each shows its first surface only).
        let mut met = 0u32;
        for j in 0..span.n {
            let p = span.pos(j);
            let (mut rgb, mut sum, mut keep) = ([0f32; 3], 0f32, 1f32);
            for (i, l) in self.layers.iter().enumerate() {
                if l.surface {
                    if met & (1 << i) != 0 {
                        continue;
                    }
                    let Some(q) = l.at(p) else { continue };
                    let v = l.sampler.sample(q, Interpolation::Nearest);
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
                let Some(v) = l.value(p) else { continue };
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
        for j in 0..span.n {
            let p = span.pos(j);
            let mut open = false;
            for (l, acc) in self.layers.iter().zip(accs.iter_mut()) {
                if acc.alpha >= self.early_stop {
                    continue;
                }
                open = true;
                let Some(v) = l.value(p) else { continue };
                let c = l.table.lookup(v);
                if c[3] > 0.0 {
                    acc.add([c[0] * c[3], c[1] * c[3], c[2] * c[3]], c[3]);
                    if depth.is_nan() && acc.alpha >= 0.5 {
                        depth = span.t(j) as f32;
                    }
                }
            }
            if !open {
                break;
            }
        }
        sum_of(&accs[..self.layers.len()], depth)
    }

    fn max(&self, span: &crate::render::span::Span) -> ColorPixel {
        let mut best = [(f32::NEG_INFINITY, f32::NAN); MAX_LAYERS];
        for j in 0..span.n {
            let p = span.pos(j);
            for (l, b) in self.layers.iter().zip(best.iter_mut()) {
                if let Some(v) = l.value(p) {
                    if v > b.0 {
                        *b = (v, span.t(j) as f32);
                    }
                }
            }
        }
        let mut accs = [Acc::default(); MAX_LAYERS];
        let mut depth = f32::NAN;
        for ((l, &(v, t)), acc) in self.layers.iter().zip(&best).zip(accs.iter_mut()) {
            if v > f32::NEG_INFINITY {
                let c = l.base.lookup(v);
                *acc = Acc {
                    rgb: [c[0] * c[3], c[1] * c[3], c[2] * c[3]],
                    alpha: c[3],
                };
                if c[3] > 0.0 && (depth.is_nan() || t < depth) {
                    depth = t;
                }
            }
        }
        sum_of(&accs[..self.layers.len()], depth)
    }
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
        ([0.0; 4], f32::NAN)
    }

    fn ray(&self, ray: &Ray, _scratch: &mut ()) -> ColorPixel {
        let Some(span) = &ray.span else {
            return self.miss();
        };
        match self.blend {
            Blend::Over => self.over(span),
            Blend::Additive => self.additive(span),
            Blend::Max => self.max(span),
        }
    }
}
