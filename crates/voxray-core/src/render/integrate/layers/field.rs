//! One layer as the layers' integrator reads it: its sampler of any voxel type, its map from
//! the base grid, the positions of its samples along a ray, and a label's smoothed indicator.

use glam::{DMat3, DVec3, Mat3, Vec3};

use super::clear::{Clear, CLEAR_RUN_BLOCKS, JUMP_MARGIN};
use crate::render::transfer::StepTable;
use crate::sampling::{Interpolation, Sampler};
use crate::volume::{AnyVolume, Geometry};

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
    pub(super) fn sample(&self, p: [f32; 3], interpolation: Interpolation) -> f32 {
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
    pub(super) unsafe fn trilinear8(
        &self,
        w: &Walk,
        j: i64,
        last: i64,
        out: &mut [f32; 8],
    ) -> bool {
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
    pub(super) fn locate(&self, p: [f32; 3]) -> (usize, [f32; 3]) {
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
    pub(super) fn trilinear_in(&self, base: usize, f: [f32; 3]) -> f32 {
        match self {
            AnySampler::U8(s) => s.trilinear_in(base, f),
            AnySampler::U16(s) => s.trilinear_in(base, f),
            AnySampler::I16(s) => s.trilinear_in(base, f),
            AnySampler::F32(s) => s.trilinear_in(base, f),
        }
    }

    /// See [`Sampler::indicator_block`].
    pub(super) fn indicator_block<const N: usize>(
        &self,
        lo: [i64; 3],
        value: f32,
        out: &mut [f32],
    ) {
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

/// A layer's sample positions along one ray: `q0 + j dq` in the layer's index space, less
/// `off`, the offset of the block of voxels given (zero for a whole volume). The positions are
/// found in the whole volume's frame and then moved by whole voxels, which is exact in f32: a
/// brick's block is read at the very positions the whole render reads.
#[derive(Clone, Copy, Default)]
pub(super) struct Walk {
    pub q0: [f32; 3],
    pub dq: [f32; 3],
    pub off: [f32; 3],
    /// `1 / dq` per axis (0 where `dq` is).
    pub inv: [f32; 3],
}

impl Walk {
    /// Sample `j`'s position (written out per axis: `array::map` is not inlined here).
    #[inline(always)]
    pub(super) fn pos(&self, j: i64) -> [f32; 3] {
        let jf = j as f32;
        [
            (self.q0[0] + jf * self.dq[0]) - self.off[0],
            (self.q0[1] + jf * self.dq[1]) - self.off[1],
            (self.q0[2] + jf * self.dq[2]) - self.off[2],
        ]
    }

    /// Sample 0's position along axis `c` in the block's frame (for the jumps' bounds).
    #[inline(always)]
    pub(super) fn start(&self, c: usize) -> f32 {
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
    pub(super) fn walk(&self, span: &crate::render::span::Span) -> Walk {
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
    pub(super) fn at(&self, w: &Walk, j: i64) -> Option<[f32; 3]> {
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
    pub(super) fn step(&self, w: &Walk, j: i64) -> Result<[f32; 3], i64> {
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
    pub(super) fn inside(&self, q: [f32; 3]) -> bool {
        (0..3).all(|c| q[c] >= self.lo[c] as f32 && q[c] <= self.hi[c] as f32)
    }

    /// The layer's value at position `q` (from [`Self::step`]), or `None` for a NaN.
    #[inline(always)]
    pub(super) fn value_at(&self, q: [f32; 3]) -> Option<f32> {
        let v = self.sampler.sample(q, self.interpolation);
        (!v.is_nan()).then_some(v)
    }

    /// The layer's value at sample `j`, or `None` outside its box, where it is transparent
    /// for certain, or NaN.
    #[inline(always)]
    pub(super) fn value(&self, w: &Walk, j: i64) -> Option<f32> {
        let v = self.sampler.sample(self.at(w, j)?, self.interpolation);
        (!v.is_nan()).then_some(v)
    }

    /// The trilinear interpolation at layer index position `q` of the indicator of `label`.
    pub(super) fn indicator(&self, q: [f32; 3], label: f32) -> f32 {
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
    pub(super) fn indicator_gradient(&self, q: [f32; 3], label: f32) -> Vec3 {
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
