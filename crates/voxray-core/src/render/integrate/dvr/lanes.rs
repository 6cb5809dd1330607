//! The AVX2 half of a DVR chunk: the table entries and the lighting of eight interior samples
//! at once (their values and gradients come from [`crate::sampling::avx2`]), lane by lane the
//! operations of [`StepTable::lookup`] and [`Lights::color`] in the same order.

use std::arch::x86_64::*;

use glam::Mat3;

use crate::render::lighting::{Lights, SPECULAR_ENTRIES};
use crate::render::transfer::StepTable;
use crate::sampling::avx2::{lerp, LANES};

/// Eight lanes per channel: `[r, g, b, a][lane]`.
pub(crate) type Rgba8 = [[f32; LANES]; 4];

#[inline]
#[target_feature(enable = "avx2")]
fn load(x: &[f32; LANES]) -> __m256 {
    // SAFETY: `x` holds eight f32.
    unsafe { _mm256_loadu_ps(x.as_ptr()) }
}

#[inline]
#[target_feature(enable = "avx2")]
fn store(v: __m256, x: &mut [f32; LANES]) {
    // SAFETY: `x` holds eight f32.
    unsafe { _mm256_storeu_ps(x.as_mut_ptr(), v) }
}

/// [`StepTable::lookup`] of eight values; a NaN is transparent.
///
/// # Safety
/// AVX2 must be available.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn lookup8(table: &StepTable, values: &[f32; LANES]) -> Rgba8 {
    let (lo, scale, lut) = table.layout();
    let v = load(values);
    let x = _mm256_mul_ps(_mm256_sub_ps(v, _mm256_set1_ps(lo)), _mm256_set1_ps(scale));
    let x = _mm256_max_ps(x, _mm256_setzero_ps());
    let x = _mm256_min_ps(x, _mm256_set1_ps((lut.len() - 1) as f32));
    let k = _mm256_cvttps_epi32(x);
    let k = _mm256_min_epi32(k, _mm256_set1_epi32(lut.len().saturating_sub(2) as i32));
    let f = _mm256_sub_ps(x, _mm256_cvtepi32_ps(k));
    let nan = _mm256_cmp_ps::<_CMP_UNORD_Q>(v, v);
    let mut at = [0i32; LANES];
    let mut t = [0f32; LANES];
    // SAFETY: `at` and `t` hold eight each.
    unsafe {
        _mm256_storeu_si256(at.as_mut_ptr() as *mut __m256i, k);
        _mm256_storeu_ps(t.as_mut_ptr(), f);
    }
    let p = lut.as_ptr() as *const f32;
    // Lanes l and l + 4 share a register, one per 128-bit half: entries k and k + 1 (four
    // floats each) load straight into the halves, each lane's fraction is broadcast into its
    // half, and the blend is done per entry; a 4 x 4 transpose within the halves then puts
    // each channel of the eight lanes in a register. (Loading both entries of a lane as one
    // row and transposing eight rows took three times the shuffles.)
    // SAFETY: 0 <= k <= len - 2, so both entries (four f32 each) lie inside `lut`.
    let entry = |l: usize, next: usize| unsafe {
        _mm256_loadu2_m128(
            p.add(4 * (at[l + 4] as usize + next)),
            p.add(4 * (at[l] as usize + next)),
        )
    };
    let blended: [__m256; 4] = std::array::from_fn(|l| {
        let w = _mm256_set_m128(_mm_set1_ps(t[l + 4]), _mm_set1_ps(t[l]));
        lerp(entry(l, 0), entry(l, 1), w)
    });
    // Rows: lanes (0, 4), (1, 5), (2, 6), (3, 7) as r g b a | r g b a.
    let t0 = _mm256_unpacklo_ps(blended[0], blended[1]); // r0 r1 g0 g1 | r4 r5 g4 g5
    let t1 = _mm256_unpackhi_ps(blended[0], blended[1]); // b0 b1 a0 a1 | b4 b5 a4 a5
    let t2 = _mm256_unpacklo_ps(blended[2], blended[3]); // r2 r3 g2 g3 | r6 r7 g6 g7
    let t3 = _mm256_unpackhi_ps(blended[2], blended[3]); // b2 b3 a2 a3 | b6 b7 a6 a7
    let channels = [
        _mm256_shuffle_ps::<0b01_00_01_00>(t0, t2),
        _mm256_shuffle_ps::<0b11_10_11_10>(t0, t2),
        _mm256_shuffle_ps::<0b01_00_01_00>(t1, t3),
        _mm256_shuffle_ps::<0b11_10_11_10>(t1, t3),
    ];
    let mut out = [[0f32; LANES]; 4];
    for (lane, c) in out.iter_mut().zip(channels) {
        store(_mm256_andnot_ps(nan, c), lane);
    }
    out
}

/// Whether every one of the eight `values` lies below `below` or above `above` (the bounds of
/// [`StepTable::clear_bounds`]): then the chunk's lookup is all zero. A NaN lane is not clear.
///
/// # Safety
/// AVX2 must be available.
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn clear8(values: &[f32; LANES], (below, above): (f32, f32)) -> bool {
    let v = load(values);
    let lo = _mm256_cmp_ps::<_CMP_LT_OQ>(v, _mm256_set1_ps(below));
    let hi = _mm256_cmp_ps::<_CMP_GT_OQ>(v, _mm256_set1_ps(above));
    _mm256_movemask_ps(_mm256_or_ps(lo, hi)) == 0xFF
}

/// The first `m` lanes of a chunk of premultiplied samples laid one under the other, front to
/// back: the transmittance each lane's sample sees within the chunk (the product of `1 - a`
/// over the lanes before it, 0 past `m`) and the transmittance the chunk lets through. Taken
/// as a scan (three shifted multiplies) rather than a chain of eight dependent ones, so a
/// ray's running state waits on one multiply per chunk.
pub(crate) struct Under8 {
    before: __m256,
    /// The transmittance after each lane (the product of `1 - a` up to it, that of all `m`
    /// lanes past `m`).
    after: __m256,
    /// The product of `1 - a` over the `m` lanes.
    pub through: f32,
}

impl Under8 {
    /// The chunk's lanes `0..m` laid under transmittance `trans`: bit `l` of the first mask
    /// where the opacity after lane `l`, `1 - trans after[l]`, reaches one half, of the second
    /// where it reaches `stop`, as the scalar DVR's one-sample `add` tests it.
    ///
    /// # Safety
    /// AVX2 must be available.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) fn reaching(&self, trans: f32, stop: f32, m: usize) -> (u32, u32) {
        let t = _mm256_mul_ps(_mm256_set1_ps(trans), self.after);
        let alpha = _mm256_sub_ps(_mm256_set1_ps(1.0), t);
        let live = (1u32 << m) - 1;
        let at = |x: f32| {
            let ge = _mm256_cmp_ps::<_CMP_GE_OQ>(alpha, _mm256_set1_ps(x));
            _mm256_movemask_ps(ge) as u32 & live
        };
        (at(0.5), at(stop))
    }

    /// The transmittance after lane `lane`, from `trans` at the chunk's start.
    ///
    /// # Safety
    /// AVX2 must be available.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) fn trans_after(&self, trans: f32, lane: usize) -> f32 {
        let mut a = [0f32; LANES];
        store(self.after, &mut a);
        trans * a[lane]
    }

    /// The chunk cut after lane `last`: the lanes past it add nothing.
    ///
    /// # Safety
    /// AVX2 must be available.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) fn cut_after(&self, last: usize) -> Under8 {
        let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let keep = _mm256_cmpgt_epi32(_mm256_set1_epi32(last as i32 + 1), lanes);
        Under8 {
            before: _mm256_and_ps(_mm256_castsi256_ps(keep), self.before),
            after: self.after,
            through: self.through,
        }
    }
}

/// [`Under8`] of `c`'s first `m` lanes.
///
/// # Safety
/// AVX2 must be available.
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn under8(c: &Rgba8, m: usize) -> Under8 {
    let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let live = _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_set1_epi32(m as i32), lanes));
    let one = _mm256_set1_ps(1.0);
    // Lanes past `m` let everything through and add nothing.
    let pass = _mm256_sub_ps(one, _mm256_and_ps(live, load(&c[3])));
    // Shift the lanes up by 1, 2 or 4, ones coming in (blends by immediates: the lanes below
    // the shift).
    let shift = |x: __m256, k: i32| {
        let from = _mm256_max_epi32(
            _mm256_sub_epi32(lanes, _mm256_set1_epi32(k)),
            _mm256_setzero_si256(),
        );
        _mm256_permutevar8x32_ps(x, from)
    };
    let up1 = |x: __m256| _mm256_blend_ps::<0b0000_0001>(shift(x, 1), one);
    let up2 = |x: __m256| _mm256_blend_ps::<0b0000_0011>(shift(x, 2), one);
    let up4 = |x: __m256| _mm256_blend_ps::<0b0000_1111>(shift(x, 4), one);
    let inclusive = _mm256_mul_ps(pass, up1(pass));
    let inclusive = _mm256_mul_ps(inclusive, up2(inclusive));
    let inclusive = _mm256_mul_ps(inclusive, up4(inclusive));
    Under8 {
        before: _mm256_and_ps(live, up1(inclusive)),
        after: inclusive,
        through: _mm256_cvtss_f32(_mm256_permutevar8x32_ps(inclusive, _mm256_set1_epi32(7))),
    }
}

/// A ray's colour as per-lane partial sums: each chunk adds its lanes' weighted colours
/// lane-wise, and the lanes are summed once, when the ray's run of chunks ends, instead of
/// three horizontal sums a chunk.
pub(crate) struct LaneSums([__m256; 3]);

impl LaneSums {
    /// # Safety
    /// AVX2 must be available.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) fn new() -> Self {
        LaneSums([_mm256_setzero_ps(); 3])
    }

    /// Add the chunk `c` (scanned as `under`) laid under transmittance `trans`.
    ///
    /// # Safety
    /// AVX2 must be available.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) fn add(&mut self, under: &Under8, c: &Rgba8, trans: f32) {
        let w = _mm256_mul_ps(under.before, _mm256_set1_ps(trans));
        for (k, sum) in self.0.iter_mut().enumerate() {
            *sum = _mm256_add_ps(*sum, _mm256_mul_ps(w, load(&c[k])));
        }
    }

    /// The colour summed over the lanes.
    ///
    /// # Safety
    /// AVX2 must be available.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) fn total(&self) -> [f32; 3] {
        self.0.map(|x| {
            let h = _mm_add_ps(_mm256_castps256_ps128(x), _mm256_extractf128_ps::<1>(x));
            let h = _mm_add_ps(h, _mm_movehl_ps(h, h));
            let h = _mm_add_ss(h, _mm_shuffle_ps::<0b01>(h, h));
            _mm_cvtss_f32(h)
        })
    }
}

/// Light eight samples: `rgba` holds straight colour and opacity, `gradient` the index-space
/// central differences per axis; on return `rgba` holds the lit colour premultiplied by the
/// opacity, as [`Lights::color`] of the normal toward lower values and then times alpha.
///
/// # Safety
/// AVX2 must be available.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn light8(
    lights: &Lights,
    to_world: &Mat3,
    gradient: &[[f32; LANES]; 3],
    rgba: &mut Rgba8,
) {
    let s = _mm256_set1_ps;
    let d = gradient.each_ref().map(|g| load(g));
    let m = to_world.to_cols_array();
    // World gradient, as `Mat3 * Vec3` (column by column). An axis-aligned volume's matrix
    // is diagonal: the products of its zeros would add only signed zeros, which change no
    // colour.
    let diagonal = [1, 2, 3, 5, 6, 7].iter().all(|&k| m[k] == 0.0);
    let g = [0, 1, 2].map(|r| {
        if diagonal {
            return _mm256_mul_ps(s(m[4 * r]), d[r]);
        }
        let acc = _mm256_mul_ps(s(m[r]), d[0]);
        let acc = _mm256_add_ps(acc, _mm256_mul_ps(s(m[3 + r]), d[1]));
        _mm256_add_ps(acc, _mm256_mul_ps(s(m[6 + r]), d[2]))
    });
    // The unit normal toward lower values, zero where the gradient is.
    let len2 = _mm256_add_ps(
        _mm256_add_ps(_mm256_mul_ps(g[0], g[0]), _mm256_mul_ps(g[1], g[1])),
        _mm256_mul_ps(g[2], g[2]),
    );
    let rcp = _mm256_div_ps(s(1.0), _mm256_sqrt_ps(len2));
    let ok = _mm256_and_ps(
        _mm256_cmp_ps::<_CMP_GT_OQ>(rcp, _mm256_setzero_ps()),
        _mm256_cmp_ps::<_CMP_LT_OQ>(rcp, s(f32::INFINITY)),
    );
    let neg = s(-0.0);
    let mut n = g.map(|c| _mm256_and_ps(ok, _mm256_mul_ps(_mm256_xor_ps(c, neg), rcp)));
    let dot = |n: &[__m256; 3], v: glam::Vec3| {
        _mm256_add_ps(
            _mm256_add_ps(_mm256_mul_ps(n[0], s(v.x)), _mm256_mul_ps(n[1], s(v.y))),
            _mm256_mul_ps(n[2], s(v.z)),
        )
    };
    // Two-sided: the normal turned toward the viewer.
    let toward = dot(&n, lights.view);
    let (ndl, ndh) = if lights.light == lights.view && lights.half == lights.view {
        // A headlight: the turned normal's dot with the light is |n . view| exactly (the
        // rounding of a negated dot is the negated rounding), with the halfway vector too.
        let d = _mm256_andnot_ps(neg, toward);
        (d, d)
    } else {
        let back = _mm256_cmp_ps::<_CMP_LT_OQ>(toward, _mm256_setzero_ps());
        n = n.map(|c| _mm256_xor_ps(c, _mm256_and_ps(back, neg)));
        (
            _mm256_max_ps(dot(&n, lights.light), _mm256_setzero_ps()),
            _mm256_max_ps(dot(&n, lights.half), _mm256_setzero_ps()),
        )
    };
    let spec = match lights.whole {
        Some((n, cut)) => specular_whole8(ndh, n, cut),
        None => specular_tabled8(lights, ndh),
    };
    let spec = _mm256_and_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(ndl, _mm256_setzero_ps()), spec);
    let l = &lights.lighting;
    let k = _mm256_add_ps(s(l.ambient), _mm256_mul_ps(s(l.diffuse), ndl));
    let sp = _mm256_mul_ps(s(l.specular), spec);
    let a = load(&rgba[3]);
    for c in rgba.iter_mut().take(3) {
        let lit = _mm256_min_ps(_mm256_add_ps(_mm256_mul_ps(load(c), k), sp), s(1.0));
        store(_mm256_mul_ps(lit, a), c);
    }
}

/// [`crate::render::lighting::whole_power`] on eight lanes, zero below `cut` (and for NaN).
///
/// # Safety
/// AVX2 must be available.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn specular_whole8(x: __m256, mut n: u32, cut: f32) -> __m256 {
    let keep = _mm256_cmp_ps::<_CMP_GE_OQ>(x, _mm256_set1_ps(cut));
    let (mut acc, mut base) = (_mm256_set1_ps(1.0), _mm256_min_ps(x, _mm256_set1_ps(1.0)));
    // Lanes below the cutoff square toward subnormals: start them at zero instead.
    base = _mm256_and_ps(keep, base);
    loop {
        if n & 1 == 1 {
            acc = _mm256_mul_ps(acc, base);
        }
        n >>= 1;
        if n == 0 {
            return _mm256_and_ps(keep, acc);
        }
        base = _mm256_mul_ps(base, base);
    }
}

/// The tabled power of eight lanes (see [`Lights::power`]).
///
/// # Safety
/// AVX2 must be available.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn specular_tabled8(lights: &Lights, ndh: __m256) -> __m256 {
    let s = _mm256_set1_ps;
    let f = _mm256_mul_ps(
        _mm256_min_ps(_mm256_max_ps(ndh, _mm256_setzero_ps()), s(1.0)),
        s(SPECULAR_ENTRIES as f32),
    );
    let i = _mm256_cvttps_epi32(f);
    let t = _mm256_sub_ps(f, _mm256_cvtepi32_ps(i));
    let table = lights.specular.as_ptr();
    debug_assert_eq!(lights.specular.len(), SPECULAR_ENTRIES + 2);
    // SAFETY: f is in [0, SPECULAR_ENTRIES], so i + 1 <= SPECULAR_ENTRIES + 1, the last entry.
    let (p0, p1) = unsafe {
        (
            _mm256_i32gather_ps::<4>(table, i),
            _mm256_i32gather_ps::<4>(table, _mm256_add_epi32(i, _mm256_set1_epi32(1))),
        )
    };
    lerp(p0, p1, t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::lighting::Lighting;
    use crate::render::transfer::TransferFunction;
    use glam::{DVec3, Vec3};

    fn rnd(seed: &mut u64) -> f32 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*seed >> 40) as f32 / (1u64 << 24) as f32
    }

    #[test]
    fn clear8_holds_exactly_when_every_lane_is_outside_the_bounds() {
        if !crate::cpu::test_can_run("avx2", crate::cpu::has_avx2()) {
            return;
        }
        let bounds = (30.0f32, 80.0f32);
        let mut seed = 11;
        let (mut clear, mut not) = (0, 0);
        for round in 0..4000 {
            // Mostly-outside chunks, so that both answers come up often.
            let mut v = [0f32; LANES].map(|_| {
                let x = rnd(&mut seed);
                if x < 0.45 {
                    x * 60.0
                } else if x < 0.9 {
                    80.0 + (x - 0.45) * 100.0
                } else {
                    30.0 + (x - 0.9) * 500.0
                }
            });
            if round % 7 == 0 {
                v[round % LANES] = f32::NAN;
            }
            if round % 11 == 0 {
                v[(round / 11) % LANES] = bounds.0;
            }
            let want = v.iter().all(|&x| x < bounds.0 || x > bounds.1);
            // SAFETY: AVX2 was checked above.
            let got = unsafe { clear8(&v, bounds) };
            assert_eq!(got, want, "{v:?}");
            if want {
                clear += 1;
            } else {
                not += 1;
            }
        }
        assert!(clear > 100 && not > 100, "{clear} clear, {not} not");
    }

    #[test]
    fn lookup8_equals_the_scalar_lookup() {
        if !crate::cpu::test_can_run("avx2", crate::cpu::has_avx2()) {
            return;
        }
        let tf = TransferFunction::from_points(&[
            (-10.0, [0.0; 4]),
            (20.0, [0.2, 0.4, 0.6, 0.0]),
            (21.5, [1.0, 0.5, 0.0, 0.7]),
            (90.0, [0.1, 0.9, 0.3, 0.2]),
        ])
        .unwrap();
        let mut seed = 3;
        for premultiply in [false, true] {
            let table = tf.for_step(0.7, premultiply);
            for _ in 0..2000 {
                let mut v = [0f32; LANES].map(|_| rnd(&mut seed) * 130.0 - 20.0);
                v[3] = f32::NAN;
                v[5] = 21.5;
                // SAFETY: AVX2 was checked above.
                let got = unsafe { lookup8(&table, &v) };
                for lane in 0..LANES {
                    let want = table.lookup(v[lane]);
                    for c in 0..4 {
                        assert_eq!(got[c][lane].to_bits(), want[c].to_bits(), "{}", v[lane]);
                    }
                }
            }
        }
    }

    #[test]
    fn under8_and_lane_sums_equal_laying_the_lanes_one_by_one() {
        if !crate::cpu::test_can_run("avx2", crate::cpu::has_avx2()) {
            return;
        }
        let mut seed = 5;
        for round in 0..3000 {
            let m = round % (LANES + 1);
            let mut c = [[0f32; LANES]; 4];
            for lane in 0..LANES {
                // Premultiplied: colour at most the opacity; some lanes transparent, some
                // nearly opaque, and the lanes past `m` hold garbage that must not count.
                let a = match round % 4 {
                    0 => rnd(&mut seed) * 0.02,
                    1 => rnd(&mut seed),
                    2 if lane % 3 == 0 => 0.0,
                    _ => 0.999 * rnd(&mut seed),
                };
                c[3][lane] = if lane < m { a } else { 7.0 };
                for k in 0..3 {
                    c[k][lane] = if lane < m { a * rnd(&mut seed) } else { -3.0 };
                }
            }
            let (mut rgb, mut trans) = ([0f32; 3], 1f32);
            for lane in 0..m {
                for k in 0..3 {
                    rgb[k] += trans * c[k][lane];
                }
                trans *= 1.0 - c[3][lane];
            }
            // SAFETY: AVX2 was checked above.
            let (got, through) = unsafe {
                let under = under8(&c, m);
                let mut sums = LaneSums::new();
                sums.add(&under, &c, 1.0);
                (sums.total(), under.through)
            };
            assert!(
                (through - trans).abs() <= 4.0 * f32::EPSILON,
                "{through} vs {trans}"
            );
            for k in 0..3 {
                assert!(
                    (got[k] - rgb[k]).abs() <= 8.0 * f32::EPSILON,
                    "{got:?} vs {rgb:?}"
                );
            }
            if m == 0 {
                assert_eq!((got, through), ([0.0; 3], 1.0));
            }
        }
    }

    #[test]
    fn light8_equals_the_scalar_lighting() {
        if !crate::cpu::test_can_run("avx2", crate::cpu::has_avx2()) {
            return;
        }
        // A whole shininess (squared) and a fractional one (tabled); a light and the
        // headlight; an axis-aligned volume and a rotated one.
        let side = Some([0.3, -0.5, 0.8]);
        let diagonal = Mat3::from_diagonal(Vec3::new(1.0, 0.5, 1.0 / 3.0));
        let rotated = Mat3::from_rotation_y(0.4) * diagonal;
        for (shininess, direction, to_world, rounds) in [
            (40.0, side, diagonal, 2000),
            (7.5, side, rotated, 500),
            (40.0, None, diagonal, 1000),
            (12.0, None, rotated, 500),
        ] {
            let lighting = Lighting {
                direction,
                shininess,
                ..Default::default()
            };
            let lights = Lights::new(&lighting, DVec3::new(0.2, 0.1, 1.0).normalize());
            assert_eq!(lights.whole.is_some(), shininess != 7.5);
            assert_eq!(lights.half == lights.view, direction.is_none());
            let mut seed = 11;
            for _ in 0..rounds {
                let mut grad = [[0f32; LANES]; 3];
                for axis in grad.iter_mut() {
                    *axis = [0f32; LANES].map(|_| rnd(&mut seed) * 40.0 - 20.0);
                }
                for axis in grad.iter_mut() {
                    axis[2] = 0.0; // a flat field: ambient only
                }
                let mut rgba = [[0f32; LANES]; 4];
                for c in rgba.iter_mut() {
                    *c = [0f32; LANES].map(|_| rnd(&mut seed));
                }
                let before = rgba;
                // SAFETY: AVX2 was checked above.
                unsafe { light8(&lights, &to_world, &grad, &mut rgba) };
                for lane in 0..LANES {
                    let g = to_world * Vec3::new(grad[0][lane], grad[1][lane], grad[2][lane]);
                    let n = (-g).normalize_or_zero();
                    let c = [0, 1, 2].map(|k| before[k][lane]);
                    let lit = lights.color(c, n);
                    let a = before[3][lane];
                    for k in 0..3 {
                        let want = lit[k] * a;
                        assert!(
                            (rgba[k][lane] - want).abs() <= 1e-6,
                            "{} vs {want}",
                            rgba[k][lane]
                        );
                    }
                    assert_eq!(rgba[3][lane], a);
                }
            }
        }
    }
}
