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

use glam::{DMat3, DVec3};

use crate::render::integrate::{ColorPixel, Integrator, Ray};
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
}

impl<'a> LayerField<'a> {
    /// The map from `base`'s index space into that of `layer` (`layer_dims` voxels).
    pub(crate) fn map(base: &Geometry, layer: &Geometry) -> (DMat3, DVec3) {
        let to_world = base.index_to_world_linear();
        let from_world = layer.index_to_world_linear().inverse();
        let shift = from_world * (DVec3::from_array(base.origin) - DVec3::from_array(layer.origin));
        (from_world * to_world, shift)
    }

    /// The layer's value at base index position `p`, or `None` outside its box (or NaN).
    #[inline]
    fn value(&self, p: [f32; 3]) -> Option<f32> {
        let q = self.linear * DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) + self.shift;
        let q = q.to_array();
        for c in 0..3 {
            if !(q[c] >= -0.5 && q[c] <= self.hi[c]) {
                return None;
            }
        }
        let v = self.sampler.sample(q.map(|x| x as f32), self.interpolation);
        (!v.is_nan()).then_some(v)
    }
}

/// The layers' integrator.
pub(crate) struct Layers<'a> {
    pub layers: Vec<LayerField<'a>>,
    pub blend: Blend,
    /// Rays stop once this opacity is reached (over, and additive once every layer has).
    pub early_stop: f32,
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
        for j in 0..span.n {
            let p = span.pos(j);
            let (mut rgb, mut sum, mut keep) = ([0f32; 3], 0f32, 1f32);
            for l in &self.layers {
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
