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
    /// A colour volume: layers 0, 1 and 2 give a sample's red, green and blue (each the
    /// matching channel of its function's straight colour), layer 3 its opacity (or, for
    /// three layers, the largest of theirs); composited front to back.
    Color,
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

    #[inline(always)]
    fn sample(&self, p: [f32; 3], interpolation: Interpolation) -> f32 {
        match self {
            AnySampler::U8(s) => s.sample(p, interpolation),
            AnySampler::U16(s) => s.sample(p, interpolation),
            AnySampler::I16(s) => s.sample(p, interpolation),
            AnySampler::F32(s) => s.sample(p, interpolation),
        }
    }

    /// Whether the vector kernels may take this layer's trilinear samples (see
    /// [`Sampler::vector_kernels`]).
    pub(crate) fn vector_kernels(
        &self,
        interpolation: Interpolation,
        kernels: crate::exec::Kernels,
    ) -> bool {
        match self {
            AnySampler::U8(s) => s.vector_kernels(interpolation, kernels),
            AnySampler::U16(s) => s.vector_kernels(interpolation, kernels),
            AnySampler::I16(s) => s.vector_kernels(interpolation, kernels),
            AnySampler::F32(s) => s.vector_kernels(interpolation, kernels),
        }
    }

    /// Trilinear values of samples `j .. j + 8` of `w` (lanes past `last` repeat it; see
    /// [`Sampler::trilinear8`]), equal to [`Self::sample`] lane by lane; `false` where the
    /// chunk reads near the data's end.
    ///
    /// # Safety
    /// AVX2 must be available and [`Self::vector_kernels`] true; `w.off` must be zero.
    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
    #[inline(always)]
    unsafe fn trilinear8(&self, w: &Walk, j: i64, last: i64, out: &mut [f32; 8]) -> bool {
        debug_assert_eq!(w.off, [0.0; 3]);
        // SAFETY: the caller's contract is the kernels'.
        unsafe {
            match self {
                AnySampler::U8(s) => values8(s, w, j, last, out),
                AnySampler::U16(s) => values8(s, w, j, last, out),
                AnySampler::I16(s) => values8(s, w, j, last, out),
                AnySampler::F32(s) => values8(s, w, j, last, out),
            }
        }
    }

    /// The cell of position `p` and the fractions in it (see [`Sampler::locate`]).
    #[inline(always)]
    fn locate(&self, p: [f32; 3]) -> (usize, [f32; 3]) {
        let (_, f, base) = match self {
            AnySampler::U8(s) => s.locate(p),
            AnySampler::U16(s) => s.locate(p),
            AnySampler::I16(s) => s.locate(p),
            AnySampler::F32(s) => s.locate(p),
        };
        (base, f)
    }

    /// The trilinear value in cell `base` at fractions `f` (see [`Sampler::trilinear_in`]).
    #[inline(always)]
    fn trilinear_in(&self, base: usize, f: [f32; 3]) -> f32 {
        match self {
            AnySampler::U8(s) => s.trilinear_in(base, f),
            AnySampler::U16(s) => s.trilinear_in(base, f),
            AnySampler::I16(s) => s.trilinear_in(base, f),
            AnySampler::F32(s) => s.trilinear_in(base, f),
        }
    }

    /// See [`Sampler::indicator_block`].
    fn indicator_block<const N: usize>(&self, lo: [i64; 3], value: f32, out: &mut [f32]) {
        match self {
            AnySampler::U8(s) => s.indicator_block::<N>(lo, value, out),
            AnySampler::U16(s) => s.indicator_block::<N>(lo, value, out),
            AnySampler::I16(s) => s.indicator_block::<N>(lo, value, out),
            AnySampler::F32(s) => s.indicator_block::<N>(lo, value, out),
        }
    }
}

/// [`AnySampler::trilinear8`] on one voxel type: a chunk a voxel or more inside the grid (most
/// are) takes the kernel without clamps, the same values to the bit.
///
/// # Safety
/// As for [`Sampler::trilinear8`].
#[cfg(all(target_arch = "x86_64", feature = "simd"))]
#[inline(always)]
unsafe fn values8<T: crate::volume::Voxel>(
    s: &Sampler<'_, T>,
    w: &Walk,
    j: i64,
    last: i64,
    out: &mut [f32; 8],
) -> bool {
    // Covers the rounding of the positions between the two ends checked.
    const MARGIN: f32 = 0.01;
    // SAFETY: the caller's contract; the unclamped kernel where `segment_inside` holds.
    unsafe {
        if s.segment_inside([w.pos(j), w.pos(last)], MARGIN) {
            s.trilinear8_inside(w.q0, w.dq, j, last, out);
            true
        } else {
            s.trilinear8(w.q0, w.dq, j, last, out)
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
    /// The layer's box in the index space of its voxels given, `[lo, hi]` per axis:
    /// `[-0.5, n - 0.5]` for a whole volume, shifted by the block's offset for a brick's block.
    pub lo: [f64; 3],
    pub hi: [f64; 3],
    /// The last voxel index per axis of the voxels given (where reads clamp).
    pub last: [f32; 3],
    /// Index of the first voxel given in the layer's whole volume (a brick's block).
    pub offset: [f32; 3],
    /// Runs where this layer alone is read take eight samples at once through the vector
    /// kernels (trilinear, not a surface, a whole volume).
    pub vector: bool,
    /// A surface layer of uint8 or uint16 labels: per label value, whether its colour is
    /// visible (what its lookup would say, without the lookup).
    pub visible: Option<Vec<bool>>,
    /// Straight colour and the opacity of one sample of the render's step.
    pub table: StepTable,
    /// Straight colour and the opacity per reference step (the colour of a maximum).
    pub base: StepTable,
    /// Draw the layer's labels as shaded surfaces (nearest sampling, `over` only).
    pub surface: bool,
    /// Index-space differences to a world gradient.
    pub grad_to_world: Mat3,
    /// Per min/max block of the layer, whether every sample in it is transparent (skipped
    /// without reading a voxel); `None` where nothing is skipped (the max blend).
    pub clear: Option<Clear>,
}

/// The transparent blocks of a layer (see [`crate::minmax`] for what a block answers for).
pub(crate) struct Clear {
    pub blocks: [usize; 3],
    pub last: [usize; 3],
    pub clear: Vec<bool>,
    /// The highest cell corner per axis (`n - 2`, at least 0).
    pub top: [f32; 3],
}

/// `floor(x)` as an integer (saturating), without the library call that `f32::floor` is on
/// baseline x86_64.
#[inline(always)]
fn floor_to_int(x: f32) -> i64 {
    let i = x as i64;
    if (i as f32) > x {
        i - 1
    } else {
        i
    }
}

/// Most blocks one run of [`Clear::last_alike`] goes through: clear ones (all skipped), and
/// ones read (fewer: a ray may stop or meet its surface inside them, the rest looked up for
/// nothing).
const CLEAR_RUN_BLOCKS: usize = 16;
const READ_RUN_BLOCKS: usize = 4;

/// A margin, in samples, that keeps a jump short of where rounding could put a boundary.
const JUMP_MARGIN: f32 = 0.01;

impl Clear {
    /// The block of layer index position `q` (inside the box).
    #[inline(always)]
    fn block(&self, q: [f32; 3]) -> [usize; 3] {
        let axis = |c: usize| {
            // Clamped as `to_index` asks (a NaN becomes 0): `clamp` and a saturating cast
            // cost more than the rest of a sample here.
            let x = if q[c] > 0.0 { q[c] } else { 0.0 };
            let x = if x < self.top[c] { x } else { self.top[c] };
            let corner = crate::sampling::to_index(x) as usize;
            (corner >> crate::minmax::BLOCK_SHIFT).min(self.last[c])
        };
        [axis(0), axis(1), axis(2)]
    }

    /// Whether the sample at layer index position `q` (inside the box) is transparent.
    #[inline(always)]
    fn at(&self, q: [f32; 3]) -> bool {
        let b = self.block(q);
        self.clear[(b[2] * self.blocks[1] + b[1]) * self.blocks[0] + b[0]]
    }

    /// The last sample from `j` on (in block `b`) before the ray reaches a block that is not
    /// alike `b` (clear where `b` is not, or the other way), through at most `blocks`
    /// blocks: runs that end at every block face would be re-planned every few samples. A
    /// sample that rounding puts over a face into an unlike block is one that a clear block
    /// leaves transparent or a run reads to no effect, as for one block.
    fn last_alike(&self, w: &Walk, j: i64, b: [usize; 3], blocks: usize) -> i64 {
        let at = |b: [usize; 3]| self.clear[(b[2] * self.blocks[1] + b[1]) * self.blocks[0] + b[0]];
        let state = at(b);
        // Block by block along the ray (a 3D DDA): per axis, the sample at which the ray
        // crosses the next face, each found afresh from the face (no sums that drift).
        let side = (1usize << crate::minmax::BLOCK_SHIFT) as f32;
        let face = |c: usize, bc: usize| -> f32 {
            let d = w.dq[c];
            let at = if d > 0.0 && bc < self.last[c] {
                (bc + 1) as f32 * side
            } else if d < 0.0 && bc > 0 {
                bc as f32 * side
            } else {
                return f32::INFINITY;
            };
            // Rounding the product by the inverse step (a few ulps) stays inside the margin.
            (at - w.start(c)) * w.inv[c]
        };
        let mut b = b;
        let mut to = [face(0, b[0]), face(1, b[1]), face(2, b[2])];
        let mut n = 1;
        loop {
            let c = if to[0] <= to[1] && to[0] <= to[2] {
                0
            } else if to[1] <= to[2] {
                1
            } else {
                2
            };
            let t = to[c];
            if t == f32::INFINITY {
                // No face ahead: the block lasts for good.
                return i64::MAX;
            }
            if n < blocks {
                if w.dq[c] > 0.0 {
                    b[c] += 1;
                } else {
                    b[c] -= 1;
                }
                if at(b) == state {
                    to[c] = face(c, b[c]);
                    n += 1;
                    continue;
                }
            }
            return floor_to_int(t - JUMP_MARGIN).max(j);
        }
    }
}

/// A layer's sample positions along one ray: `q0 + j dq` in the layer's index space, less
/// `off`, the offset of the block of voxels given (zero for a whole volume). The positions are
/// found in the whole volume's frame and then moved by whole voxels, which is exact in f32: a
/// brick's block is read at the very positions the whole render reads.
#[derive(Clone, Copy, Default)]
struct Walk {
    q0: [f32; 3],
    dq: [f32; 3],
    off: [f32; 3],
    /// `1 / dq` per axis (0 where `dq` is).
    inv: [f32; 3],
}

impl Walk {
    /// Sample `j`'s position (written out per axis: `array::map` is not inlined here).
    #[inline(always)]
    fn pos(&self, j: i64) -> [f32; 3] {
        let jf = j as f32;
        [
            (self.q0[0] + jf * self.dq[0]) - self.off[0],
            (self.q0[1] + jf * self.dq[1]) - self.off[1],
            (self.q0[2] + jf * self.dq[2]) - self.off[2],
        ]
    }

    /// Sample 0's position along axis `c` in the block's frame (for the jumps' bounds).
    #[inline(always)]
    fn start(&self, c: usize) -> f32 {
        self.q0[c] - self.off[c]
    }
}

impl<'a> LayerField<'a> {
    /// The map from `base`'s index space into that of `layer` (`layer_dims` voxels).
    pub(crate) fn map(base: &Geometry, layer: &Geometry) -> (DMat3, DVec3) {
        let to_world = base.index_to_world_linear();
        let from_world = layer.index_to_world_linear().inverse();
        let shift = from_world * (DVec3::from_array(base.origin) - DVec3::from_array(layer.origin));
        (from_world * to_world, shift)
    }

    /// This layer's sample positions along the ray of `span`.
    fn walk(&self, span: &crate::render::span::Span) -> Walk {
        let a = DVec3::from_array(span.a.map(f64::from));
        let d = DVec3::from_array(span.delta.map(f64::from));
        let dq = (self.linear * d).as_vec3().to_array();
        Walk {
            q0: (self.linear * a + self.shift).as_vec3().to_array(),
            dq,
            off: self.offset,
            inv: dq.map(|d| if d == 0.0 { 0.0 } else { 1.0 / d }),
        }
    }

    /// Sample `j`'s position in this layer, or `None` outside its box or where the layer is
    /// transparent for certain.
    #[inline(always)]
    fn at(&self, w: &Walk, j: i64) -> Option<[f32; 3]> {
        let q = w.pos(j);
        for c in 0..3 {
            if !(q[c] >= self.lo[c] as f32 && q[c] <= self.hi[c] as f32) {
                return None;
            }
        }
        match &self.clear {
            Some(clear) if clear.at(q) => None,
            _ => Some(q),
        }
    }

    /// Sample `j` of this layer: `Ok(q)`, its position, when it must be read; `Err(k)` when
    /// the layer has nothing to add from it to sample `k`, the last of a run from `j` that
    /// lies outside its box or in one transparent block.
    #[inline]
    fn step(&self, w: &Walk, j: i64) -> Result<[f32; 3], i64> {
        let jf = j as f32;
        let q = w.pos(j);
        if !self.inside(q) {
            // Before the box: up to just short of the entry; past it: for good.
            let (mut enter, mut exit) = (f32::NEG_INFINITY, f32::INFINITY);
            for c in 0..3 {
                let (lo, hi, d) = (
                    self.lo[c] as f32 - w.start(c),
                    self.hi[c] as f32 - w.start(c),
                    w.dq[c],
                );
                if d == 0.0 {
                    if lo > 0.0 || hi < 0.0 {
                        return Err(i64::MAX);
                    }
                    continue;
                }
                let (a, b) = if d > 0.0 {
                    (lo / d, hi / d)
                } else {
                    (hi / d, lo / d)
                };
                enter = enter.max(a);
                exit = exit.min(b);
            }
            if enter > exit || jf > exit {
                return Err(i64::MAX);
            }
            return Err(((enter - JUMP_MARGIN).floor() as i64 - 1).max(j));
        }
        let Some(clear) = self.clear.as_ref() else {
            return Ok(q);
        };
        let b = clear.block(q);
        if !clear.clear[(b[2] * clear.blocks[1] + b[1]) * clear.blocks[0] + b[0]] {
            return Ok(q);
        }
        Err(clear.last_alike(w, j, b, CLEAR_RUN_BLOCKS))
    }

    /// Whether layer index position `q` lies in the layer's box.
    #[inline(always)]
    fn inside(&self, q: [f32; 3]) -> bool {
        (0..3).all(|c| q[c] >= self.lo[c] as f32 && q[c] <= self.hi[c] as f32)
    }

    /// The layer's value at position `q` (from [`Self::step`]), or `None` for a NaN.
    #[inline(always)]
    fn value_at(&self, q: [f32; 3]) -> Option<f32> {
        let v = self.sampler.sample(q, self.interpolation);
        (!v.is_nan()).then_some(v)
    }

    /// The layer's value at sample `j`, or `None` outside its box, where it is transparent
    /// for certain, or NaN.
    #[inline(always)]
    fn value(&self, w: &Walk, j: i64) -> Option<f32> {
        let v = self.sampler.sample(self.at(w, j)?, self.interpolation);
        (!v.is_nan()).then_some(v)
    }

    /// The trilinear interpolation at layer index position `q` of the indicator of `label`.
    fn indicator(&self, q: [f32; 3], label: f32) -> f32 {
        let top = self.last;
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
        // The stencil reaches 1.5 voxels and trilinear reads one more: the indicator of the
        // 6 x 6 x 6 voxels from `floor(q) - 2` on, read once (clamped into the grid, as the
        // interpolation clamps).
        let base = q.map(|x| x.floor() - 2.0);
        let mut local = [0f32; 216];
        self.sampler
            .indicator_block::<6>(base.map(|b| b as i64), label, &mut local);
        let ind = |x: [f32; 3]| -> f32 {
            // At least half a voxel above `base` (the stencil reaches 1.5 voxels below `q`,
            // `base` lies 2 below `floor(q)`): the cast floors, where `floor` is a library
            // call on baseline x86_64.
            let l = [x[0] - base[0], x[1] - base[1], x[2] - base[2]];
            let i = l.map(|v| (v as usize).min(4));
            let f = [0, 1, 2].map(|c| l[c] - i[c] as f32);
            let mut sum = 0.0;
            for corner in 0..8 {
                let pick = |c: usize| (corner >> c) & 1;
                let (x, y, z) = (i[0] + pick(0), i[1] + pick(1), i[2] + pick(2));
                let w: f32 = (0..3)
                    .map(|c| if pick(c) == 1 { f[c] } else { 1.0 - f[c] })
                    .product();
                sum += w * local[(z * 6 + y) * 6 + x];
            }
            sum
        };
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
                    sum += wa * wb * (ind(hi) - ind(lo));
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
