//! The numbers of the vertices on a cell's twelve edges, and its triangles from them, with
//! AVX-512: the fill pass's work per mixed cell.
//!
//! A vertex's number is its edge row and word's first number plus the crossed edges below it
//! in the word (`marching_cubes.rs`). The twelve edges of a cell lie on twelve bit rows fixed
//! for a row of cells, at x = `i` or `i + 1`; so for the cells of one word the twelve rows'
//! words and first numbers are loaded once ([`WordRows`]), and each cell's twelve numbers are
//! two masks, two population counts and two adds. Its (up to four) triangles are then one
//! permute of those numbers by the surface's edge list and one masked store, instead of a
//! count and a write per edge.

#[cfg(all(target_arch = "x86_64", feature = "simd"))]
use std::arch::x86_64::*;

use crate::mesh::cell_surface::{QuickSurface, EDGE_DX};

/// Lanes (edges `0..8`, and `8..12` in the low half of the second vector) at x = `i + 1`.
const fn dx_mask(from: usize) -> u8 {
    let mut m = 0u8;
    let mut l = 0;
    while l < 8 && from + l < 12 {
        if EDGE_DX[from + l] == 1 {
            m |= 1 << l;
        }
        l += 1;
    }
    m
}
const DX_LO: u8 = dx_mask(0);
const DX_HI: u8 = dx_mask(8);

/// The bit words and first numbers of a cell row's twelve edge rows at one word: edges
/// `0..8` in the first vector of each pair, `8..12` in the second (its upper four lanes 0).
#[cfg(all(target_arch = "x86_64", feature = "simd"))]
pub(super) struct WordRows {
    bits: [__m512i; 2],
    first: [__m512i; 2],
}

#[cfg(all(target_arch = "x86_64", feature = "simd"))]
impl WordRows {
    /// Word `w` of the rows starting at `edge_rows[e]` (element offsets into `bits` and
    /// `first`, which share a layout).
    ///
    /// # Safety
    /// AVX-512 F must be available.
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(super) fn load(edge_rows: &[usize; 12], w: usize, bits: &[u64], first: &[u32]) -> Self {
        let (mut b, mut f) = ([0u64; 16], [0u64; 16]);
        for e in 0..12 {
            b[e] = bits[edge_rows[e] + w];
            f[e] = first[edge_rows[e] + w] as u64;
        }
        let at = |v: &[u64; 16], h: usize| {
            // SAFETY: lanes 8 h .. 8 h + 8 of sixteen.
            unsafe { _mm512_loadu_si512(v.as_ptr().add(8 * h) as *const _) }
        };
        WordRows {
            bits: [at(&b, 0), at(&b, 1)],
            first: [at(&f, 0), at(&f, 1)],
        }
    }

    /// The numbers of cell `64 w + b`'s twelve edge vertices (lanes `0..12`; the uncrossed
    /// edges' are not used), for `b < 63` (at 63 the `i + 1` edges lie in the next word).
    ///
    /// # Safety
    /// AVX-512 F and VPOPCNTDQ must be available.
    #[inline]
    #[target_feature(enable = "avx512f,avx512vpopcntdq")]
    pub(super) fn ids(&self, b: u32) -> __m512i {
        debug_assert!(b < 63);
        let (at, next) = (
            _mm512_set1_epi64(((1u64 << b) - 1) as i64),
            _mm512_set1_epi64(((1u64 << (b + 1)) - 1) as i64),
        );
        let below = [
            _mm512_mask_blend_epi64(DX_LO, at, next),
            _mm512_mask_blend_epi64(DX_HI, at, next),
        ];
        let id = |h: usize| {
            let n = _mm512_popcnt_epi64(_mm512_and_si512(self.bits[h], below[h]));
            _mm512_cvtepi64_epi32(_mm512_add_epi64(self.first[h], n))
        };
        _mm512_inserti64x4::<1>(_mm512_castsi256_si512(id(0)), id(1))
    }
}

/// Write `quick`'s four triangles (those past its count name edge 0, and are overwritten or
/// never counted) by the vertex numbers `ids`, at `out`.
///
/// # Safety
/// AVX-512 F must be available, and `out` valid for writing twelve `u32`.
#[cfg(all(target_arch = "x86_64", feature = "simd"))]
#[inline]
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn write_triangles(quick: &QuickSurface, ids: __m512i, out: *mut u32) {
    // SAFETY: a QuickSurface is 16 bytes (its layout is `repr(C, align(16))`): the twelve
    // edge numbers, then the counts and padding, which pick lanes the store leaves out.
    let edges = unsafe { _mm_load_si128(quick as *const QuickSurface as *const __m128i) };
    let edges = _mm512_and_si512(_mm512_cvtepu8_epi32(edges), _mm512_set1_epi32(15));
    let tris = _mm512_permutexvar_epi32(edges, ids);
    // SAFETY: the caller makes the twelve slots writable.
    unsafe { _mm512_mask_storeu_epi32(out as *mut i32, 0x0FFF, tris) };
}

#[cfg(all(test, target_arch = "x86_64", feature = "simd"))]
mod tests {
    use super::*;

    #[test]
    fn the_lane_masks_name_the_edges_at_x_plus_one() {
        for e in 0..12 {
            let m = if e < 8 { DX_LO >> e } else { DX_HI >> (e - 8) };
            assert_eq!((m & 1) as usize, EDGE_DX[e], "edge {e}");
        }
    }

    #[test]
    fn vector_ids_and_triangles_equal_the_bit_counts() {
        if !crate::cpu::test_can_run("avx512", crate::cpu::has_avx512()) {
            return;
        }
        let mut seed = 7u64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        let words = 3;
        let bits: Vec<u64> = (0..12 * words * 2).map(|_| rnd()).collect();
        let first: Vec<u32> = (0..bits.len())
            .map(|_| (rnd() % 1_000_000) as u32)
            .collect();
        let edge_rows: [usize; 12] = std::array::from_fn(|e| (23 - e) * words);
        for w in 0..words {
            // SAFETY: checked above.
            let rows = unsafe { WordRows::load(&edge_rows, w, &bits, &first) };
            for b in 0..63u32 {
                let mut got = [0u32; 16];
                // SAFETY: checked above; `got` holds sixteen u32.
                unsafe {
                    _mm512_storeu_si512(got.as_mut_ptr() as *mut _, rows.ids(b));
                }
                let i = 64 * w + b as usize;
                for e in 0..12 {
                    let x = i + EDGE_DX[e];
                    let at = edge_rows[e] + x / 64;
                    let want = first[at] + (bits[at] & ((1u64 << (x % 64)) - 1)).count_ones();
                    assert_eq!(got[e], want, "word {w} bit {b} edge {e}");
                }
                let quick = QuickSurface {
                    tris: std::array::from_fn(|t| {
                        std::array::from_fn(|c| ((b as usize + 5 * t + c) % 12) as u8)
                    }),
                    triangles: 4,
                    centres: 0,
                };
                let mut out = [[u32::MAX; 3]; 5];
                // SAFETY: checked above; `out` holds fifteen u32.
                unsafe { write_triangles(&quick, rows.ids(b), out.as_mut_ptr() as *mut u32) };
                for t in 0..4 {
                    assert_eq!(out[t], quick.tris[t].map(|e| got[e as usize]));
                }
                assert_eq!(out[4], [u32::MAX; 3], "nothing past the four triangles");
            }
        }
    }
}
