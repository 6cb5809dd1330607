//! Which voxels of a grid row lie above the level, as a bit mask: the first thing marching
//! cubes computes for every voxel, so the one pass over all of the data.
//!
//! With AVX2, 32 voxels (8 for `f32`) are compared at once in the voxel type and their sign
//! bits collected by one `movemask`; the portable path compares one voxel at a time and packs
//! eight 0/1 bytes into eight bits by one multiplication. Both give the bits of
//! `to_f32() > level` (a NaN is not above), which the tests check at the types' ends.

#[cfg(all(target_arch = "x86_64", feature = "simd"))]
use std::arch::x86_64::*;

use crate::volume::{Voxel, VoxelKind};

/// `out[w]` bit `b`: whether `row[64 * w + b] > level`; bits past the row's end are 0.
/// `flags` is scratch for the portable path; `avx2` says the AVX2 kernel may run (the caller
/// checked the CPU, see [`crate::Kernels::avx2`]).
pub(super) fn above<T: Voxel>(
    row: &[T],
    level: f32,
    avx2: bool,
    flags: &mut Vec<u8>,
    out: &mut [u64],
) {
    debug_assert_eq!(out.len(), row.len().div_ceil(64));
    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
    if avx2 {
        // SAFETY: the caller says AVX2 is available, all `above_avx2` needs beyond its
        // arguments' own validity.
        unsafe { above_avx2(row, level, out) };
        return;
    }
    let _ = avx2;
    portable(row, level, flags, out);
}

/// The portable path: 0/1 bytes (a loop that vectorizes), eight at a time into bits.
fn portable<T: Voxel>(row: &[T], level: f32, flags: &mut Vec<u8>, out: &mut [u64]) {
    flags.clear();
    T::flag_above(row, level, flags);
    flags.resize(row.len().next_multiple_of(64), 0);
    for (word, bytes) in out.iter_mut().zip(flags.chunks_exact(64)) {
        let mut bits = 0u64;
        for (b, eight) in bytes.chunks_exact(8).enumerate() {
            let e = u64::from_le_bytes(eight.try_into().unwrap_or([0; 8]));
            bits |= (e.wrapping_mul(0x0102_0408_1020_4080) >> 56) << (8 * b);
        }
        *word = bits;
    }
}

#[cfg(all(target_arch = "x86_64", feature = "simd"))]
/// How an integer voxel compares with the level: above it exactly when above `floor(level)`.
enum Cut {
    /// No value is above (a NaN level, or one at or past the type's maximum).
    None,
    /// Every value is above (a level below the type's minimum).
    All,
    /// Above when greater than this.
    Above(i32),
}

#[cfg(all(target_arch = "x86_64", feature = "simd"))]
fn cut(level: f32, min: f32, max: f32) -> Cut {
    let t = level.floor();
    if level.is_nan() || t >= max {
        Cut::None
    } else if t < min {
        Cut::All
    } else {
        Cut::Above(t as i32)
    }
}

#[cfg(all(target_arch = "x86_64", feature = "simd"))]
/// [`above`] with AVX2.
///
/// # Safety
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
unsafe fn above_avx2<T: Voxel>(row: &[T], level: f32, out: &mut [u64]) {
    out.fill(0);
    let n = row.len();
    let (min, max) = match T::KIND {
        VoxelKind::U8 => (0.0, 255.0),
        VoxelKind::U16 => (0.0, 65535.0),
        VoxelKind::I16 => (-32768.0, 32767.0),
        VoxelKind::F32 => (f32::NEG_INFINITY, f32::INFINITY),
    };
    let t = match (T::KIND, cut(level, min, max)) {
        (VoxelKind::F32, _) => 0,
        (_, Cut::None) => return,
        (_, Cut::All) => {
            for (w, word) in out.iter_mut().enumerate() {
                let left = n - 64 * w;
                *word = if left >= 64 { !0 } else { (1u64 << left) - 1 };
            }
            return;
        }
        (_, Cut::Above(t)) => t,
    };
    // Per step, `lanes` voxels into bits `done..done + lanes` (lanes divides 64).
    let lanes = if T::KIND == VoxelKind::F32 { 8 } else { 32 };
    let mut done = 0;
    while done + lanes <= n {
        // SAFETY: the step reads `lanes` elements from `done`, inside `row` by the loop
        // condition.
        out[done / 64] |= unsafe { step(row.as_ptr().add(done), level, t) } << (done % 64);
        done += lanes;
    }
    if done < n {
        // The tail through a full step's buffer, padded with a value that is never above
        // (and masked off besides).
        let mut tail = [T::NEVER_ABOVE; 32];
        tail[..n - done].copy_from_slice(&row[done..]);
        // SAFETY: `tail` holds 32 elements, at least one step.
        let bits = unsafe { step(tail.as_ptr(), level, t) };
        out[done / 64] |= (bits & ((1u64 << (n - done)) - 1)) << (done % 64);
    }
}

#[cfg(all(target_arch = "x86_64", feature = "simd"))]
/// Bits of the `lanes` elements at `p` (32, or 8 for `f32`) that lie above the level (`t`:
/// its integer cut, for the integer types).
///
/// # Safety
/// The CPU must have AVX2, and `p` must point at `lanes` readable elements.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn step<T: Voxel>(p: *const T, level: f32, t: i32) -> u64 {
    // SAFETY: the caller makes the reads valid; the element type is the kind's (the `Voxel`
    // types are exactly these four), checked by size too.
    unsafe {
        match T::KIND {
            VoxelKind::U8 => {
                assert_eq!(size_of::<T>(), 1);
                let v = _mm256_loadu_si256(p as *const __m256i);
                // Unsigned order by flipping the sign bit, then a signed compare.
                let flip = _mm256_set1_epi8(i8::MIN);
                let tv = _mm256_set1_epi8((t as u8 ^ 0x80) as i8);
                let gt = _mm256_cmpgt_epi8(_mm256_xor_si256(v, flip), tv);
                _mm256_movemask_epi8(gt) as u32 as u64
            }
            VoxelKind::U16 | VoxelKind::I16 => {
                assert_eq!(size_of::<T>(), 2);
                let a = _mm256_loadu_si256(p as *const __m256i);
                let b = _mm256_loadu_si256(p.add(16) as *const __m256i);
                let (flip, tv) = if T::KIND == VoxelKind::U16 {
                    (i16::MIN, (t as u16 ^ 0x8000) as i16)
                } else {
                    (0, t as i16)
                };
                let (flip, tv) = (_mm256_set1_epi16(flip), _mm256_set1_epi16(tv));
                let ga = _mm256_cmpgt_epi16(_mm256_xor_si256(a, flip), tv);
                let gb = _mm256_cmpgt_epi16(_mm256_xor_si256(b, flip), tv);
                // Packing works per 128-bit half: a0 b0 a1 b1; the permute puts the quarters
                // back in order a0 a1 b0 b1.
                let packed = _mm256_packs_epi16(ga, gb);
                let ordered = _mm256_permute4x64_epi64::<0b11_01_10_00>(packed);
                _mm256_movemask_epi8(ordered) as u32 as u64
            }
            VoxelKind::F32 => {
                assert_eq!(size_of::<T>(), 4);
                let v = _mm256_loadu_ps(p as *const f32);
                // Ordered and not signalling: a NaN is not above.
                let gt = _mm256_cmp_ps::<_CMP_GT_OQ>(v, _mm256_set1_ps(level));
                _mm256_movemask_ps(gt) as u32 as u64
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both paths against the plain float compare, on rows that mix the type's ends with
    /// values next to the level, at lengths that leave tails.
    fn check<T: Voxel>(values: &[T], levels: &[f32]) {
        for len in [0, 1, 31, 32, 33, 64, 65, 100, 129] {
            let row: Vec<T> = (0..len)
                .map(|i| values[(i * 7 + i / 3) % values.len()])
                .collect();
            for &level in levels {
                let want: Vec<u64> = (0..len.div_ceil(64))
                    .map(|w| {
                        (0..64)
                            .filter(|b| 64 * w + b < len)
                            .filter(|b| row[64 * w + b].to_f32() > level)
                            .fold(0u64, |m, b| m | 1 << b)
                    })
                    .collect();
                let mut got = vec![!0u64; want.len()];
                above(
                    &row,
                    level,
                    crate::cpu::has_avx2(),
                    &mut Vec::new(),
                    &mut got,
                );
                assert_eq!(got, want, "{} level {level} len {len}", T::NAME);
                let mut got = vec![!0u64; want.len()];
                portable(&row, level, &mut Vec::new(), &mut got);
                assert_eq!(got, want, "portable {} level {level} len {len}", T::NAME);
            }
        }
    }

    #[test]
    fn masks_equal_the_float_compare_at_the_type_ends() {
        let ends = [
            -1e9, -32769.0, -32768.5, -0.5, 0.0, 0.5, 99.5, 100.0, 254.5, 255.0, 255.5,
        ];
        let more = [65534.5, 65535.0, 65535.5, 32766.5, 32767.0, 1e9, f32::NAN];
        let levels: Vec<f32> = ends.iter().chain(&more).copied().collect();
        check::<u8>(&[0, 1, 99, 100, 101, 127, 128, 129, 254, 255], &levels);
        check::<u16>(&[0, 1, 100, 255, 32767, 32768, 65534, 65535], &levels);
        check::<i16>(&[-32768, -32767, -1, 0, 1, 100, 32766, 32767], &levels);
        let floats = [
            f32::NAN,
            f32::NEG_INFINITY,
            -1.0,
            0.0,
            99.5,
            100.0,
            1e9,
            f32::INFINITY,
        ];
        check::<f32>(&floats, &levels);
    }
}
