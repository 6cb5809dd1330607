//! The cases of a word of 64 cells at once, from the above-level masks of the four voxel
//! rows around them.
//!
//! A cell's case has bit `c` set when its corner `c` lies above the level; corner `c` is
//! voxel `x + (c & 1)` of row `c >> 1` of the cell's four rows. So the cases of the 64 cells
//! of a word are an 8 x 64 bit matrix (one row per corner: a row mask, or the mask shifted by
//! one voxel) read column by column. With AVX-512 the transpose is three instructions: a byte
//! permute gathers each group of eight cells' bytes from the eight rows into one quadword,
//! a GF(2) affine transform with the unit vectors transposes every quadword's 8 x 8 bits
//! (its matrix operand is the data itself), and a compress keeps the bytes of the mixed cells.
//! Taking a cell's case bit by bit instead costs some thirty instructions per cell.

#[cfg(all(target_arch = "x86_64", feature = "simd"))]
use std::arch::x86_64::*;

/// The corner rows of cells `64 w ..` of a row of cells: row `c` holds bit `x` for corner `c`
/// of cell `64 w + x`. `quad` are the masks of the four voxel rows (corners `2 r`, `2 r + 1`
/// lie on row `r`).
#[inline(always)]
pub(super) fn corner_rows(quad: [&[u64]; 4], w: usize) -> [u64; 8] {
    let mut rows = [0u64; 8];
    for (r, row) in quad.iter().enumerate() {
        let next = row.get(w + 1).copied().unwrap_or(0);
        rows[2 * r] = row[w];
        // Bit x: voxel x + 1, the top bit from the next word.
        rows[2 * r + 1] = (row[w] >> 1) | (next << 63);
    }
    rows
}

/// The cases of the cells whose bits are set in `cells`, in order of `x`, into the first
/// `cells.count_ones()` bytes of `out`; `rows` from [`corner_rows`].
///
/// # Safety
/// [`crate::cpu::has_avx512`] must be true.
#[cfg(all(target_arch = "x86_64", feature = "simd"))]
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vbmi,avx512vbmi2,gfni")]
pub(super) unsafe fn cases64(rows: &[u64; 8], cells: u64, out: &mut [u8; 64]) {
    // Quadword 7 - c holds corner row c, so that the transposed bits come out in corner order
    // (the affine transform numbers its matrix rows from the top).
    let v = _mm512_set_epi64(
        rows[0] as i64,
        rows[1] as i64,
        rows[2] as i64,
        rows[3] as i64,
        rows[4] as i64,
        rows[5] as i64,
        rows[6] as i64,
        rows[7] as i64,
    );
    // Byte 8 q + r from byte 8 r + q: quadword q gets byte q (cells 8 q .. 8 q + 8) of every row.
    const GROUP: [u8; 64] = {
        let mut idx = [0u8; 64];
        let mut i = 0;
        while i < 64 {
            idx[i] = ((i % 8) * 8 + i / 8) as u8;
            i += 1;
        }
        idx
    };
    // SAFETY: GROUP holds 64 bytes.
    let group = unsafe { _mm512_loadu_si512(GROUP.as_ptr() as *const _) };
    let t = _mm512_permutexvar_epi8(group, v);
    // Byte k of each quadword the unit vector k: the transform's byte k is then the matrix's
    // column k, that is bit k of every row, i.e. cell 8 q + k's case.
    let unit = _mm512_set1_epi64(0x8040_2010_0804_0201_u64 as i64);
    let cases = _mm512_gf2p8affine_epi64_epi8::<0>(unit, t);
    // A whole store after the compress (not the compress's masked store), so that the byte
    // loads that follow take their bytes from it straight away.
    let kept = _mm512_maskz_compress_epi8(cells, cases);
    // SAFETY: `out` holds 64 bytes.
    unsafe { _mm512_storeu_si512(out.as_mut_ptr() as *mut _, kept) };
}

/// [`cases64`] bit by bit (where AVX-512 is absent, and the tests' reference).
pub(super) fn cases_portable(rows: &[u64; 8], cells: u64, out: &mut [u8; 64]) {
    let mut bits = cells;
    let mut n = 0;
    while bits != 0 {
        let x = bits.trailing_zeros();
        bits &= bits - 1;
        out[n] = (0..8).fold(0u8, |case, c| case | (((rows[c] >> x) & 1) as u8) << c);
        n += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rnd(seed: &mut u64) -> u64 {
        *seed ^= *seed << 13;
        *seed ^= *seed >> 7;
        *seed ^= *seed << 17;
        *seed
    }

    #[test]
    fn portable_cases_follow_the_corner_numbering() {
        // One cell at x = 5 (word 0) with corners 1 (row 0, x + 1) and 6 (row 3, x) above.
        let (r0, r3) = ([1u64 << 6], [1u64 << 5]);
        let zero = [0u64];
        let rows = corner_rows([&r0, &zero, &zero, &r3], 0);
        let mut out = [0u8; 64];
        cases_portable(&rows, 1 << 5, &mut out);
        assert_eq!(out[0], 0b0100_0010);
        // The top cell of a word takes its x + 1 corners from the next word.
        let (a, b) = ([0u64, 1], [1u64 << 63, 0]);
        let rows = corner_rows([&a, &b, &a, &b], 0);
        cases_portable(&rows, 1 << 63, &mut out);
        assert_eq!(out[0], 0b0110_0110);
    }

    #[test]
    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
    fn vector_cases_equal_the_portable_ones() {
        if !crate::cpu::test_can_run("avx512", crate::cpu::has_avx512()) {
            return;
        }
        let mut seed = 99;
        for round in 0..5000 {
            let rows: [u64; 8] = std::array::from_fn(|_| rnd(&mut seed));
            // Sparse, dense, empty and full cell masks.
            let cells = match round % 4 {
                0 => rnd(&mut seed) & rnd(&mut seed) & rnd(&mut seed),
                1 => rnd(&mut seed) | rnd(&mut seed),
                2 => 0,
                _ => !0,
            };
            let (mut want, mut got) = ([0u8; 64], [0u8; 64]);
            cases_portable(&rows, cells, &mut want);
            // SAFETY: AVX-512 with GFNI was checked above.
            unsafe { cases64(&rows, cells, &mut got) };
            let n = cells.count_ones() as usize;
            assert_eq!(got[..n], want[..n], "cells {cells:#x}");
        }
    }
}
