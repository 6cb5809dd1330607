//! Rays in index space: each pixel's ray clipped to the volume's box and clip surfaces, and
//! the samples along it that a brick of the volume owns.
//!
//! Samples lie at `t_k = (k + s) * step` for whole `k`, measured from the ray's start, where
//! `s = 0.5` or a per-pixel seeded jitter in `[0, 1)`. Anchoring samples to the ray, not to the
//! box entry, is what lets any brick of a volume take exactly the samples the whole volume
//! would.

use glam::DVec3;

use crate::camera::ResolvedCamera;
use crate::clip::{clip_interval, Clipping};
use crate::ray::intersect_box_inv;
use crate::render::composite::GlobalGrid;

/// The samples one brick owns on one ray: `j` in `[j0, j1)` of the ray's `n` global samples,
/// sample `j` at global index position `a + j * delta` and ray parameter `t0 + j * step`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Span {
    pub a: [f32; 3],
    pub delta: [f32; 3],
    pub j0: i64,
    pub j1: i64,
    pub n: i64,
    pub t0: f64,
    pub step: f64,
    pub t_in: f64,
    pub t_out: f64,
    /// Bound on the rounding error of sample positions, index units.
    pub margin: f32,
}

impl Span {
    #[inline(always)]
    pub(crate) fn pos(&self, j: i64) -> [f32; 3] {
        let j = j as f32;
        [
            self.a[0] + j * self.delta[0],
            self.a[1] + j * self.delta[1],
            self.a[2] + j * self.delta[2],
        ]
    }

    #[inline(always)]
    pub(crate) fn t(&self, j: i64) -> f64 {
        self.t0 + j as f64 * self.step
    }

    /// The length of ray that sample `j` stands for: `step`, except that the first and the last
    /// sample reach to the box faces, so the weights add up to the chord exactly.
    #[inline]
    pub(crate) fn weight(&self, j: i64) -> f64 {
        let t = self.t(j);
        let lo = if j == 0 {
            self.t_in
        } else {
            t - 0.5 * self.step
        };
        let hi = if j == self.n - 1 {
            self.t_out
        } else {
            t + 0.5 * self.step
        };
        hi - lo
    }
}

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

    /// The outward normal, in index space (a covector, as the half-spaces are), of the surface
    /// a ray enters the kept volume through at index point `p`: the clip plane or box face
    /// that `p` lies on (the nearest of them, within rounding).
    pub(crate) fn entry_normal(&self, p: [f64; 3]) -> [f64; 3] {
        let mut best = (f64::INFINITY, [0.0; 3]);
        for h in &self.clip {
            let len = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt();
            if len > 0.0 {
                let d = (h[0] * p[0] + h[1] * p[1] + h[2] * p[2] + h[3]).abs() / len;
                if d < best.0 {
                    best = (d, [-h[0], -h[1], -h[2]]);
                }
            }
        }
        for a in 0..3 {
            let mut n = [0.0; 3];
            for (face, sign) in [(-0.5, -1.0), (self.global_hi[a], 1.0)] {
                let d = (p[a] - face).abs();
                if d < best.0 {
                    n[a] = sign;
                    best = (d, n);
                    n = [0.0; 3];
                }
            }
        }
        best.1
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
        // A ray in the plane of an inner face (parallel to an axis) lies in both bricks' closed
        // boxes: it belongs to the one above the face alone.
        let on_upper_face = |a: usize| {
            d[a] == 0.0 && o[a] >= self.brick_hi[a] && self.brick_hi[a] < self.global_hi[a]
        };
        let owned = if whole {
            Some((t_in, t_out))
        } else if (0..3).any(on_upper_face) {
            None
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
