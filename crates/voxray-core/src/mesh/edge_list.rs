//! A slab's crossed edges as a list, made with AVX-512.
//!
//! The list holds, per edge in the order its vertex is numbered, its first grid point, its
//! axis and that point's element index, one array each; it is made a word of a bit row at a
//! time (the word's set bits compressed into positions). Its vertices are then taken eight
//! edges at a time by the one vertex kernel, [`crate::mesh::edge_vertices::EdgeMaths::vertices8`].

use std::arch::x86_64::*;

use crate::mesh::edge_vertices::{Batch, LANES};

/// Room past the list's end that every array keeps: a word's pushes write whole vectors of
/// 16 (up to 64 edges).
const SLACK: usize = 64;

/// A slab's crossed edges in the order their vertices are numbered (see the module docs).
#[derive(Default)]
pub(crate) struct EdgeList {
    len: usize,
    x: Vec<i32>,
    j: Vec<i32>,
    k: Vec<i32>,
    axis: Vec<i32>,
    at: Vec<u64>,
}

impl EdgeList {
    pub(crate) const fn new() -> Self {
        EdgeList {
            len: 0,
            x: Vec::new(),
            j: Vec::new(),
            k: Vec::new(),
            axis: Vec::new(),
            at: Vec::new(),
        }
    }

    /// Empty the list, with room for `n` edges. The arrays never shrink, so a thread's list
    /// is zeroed once, not per slab.
    pub(crate) fn reset(&mut self, n: usize) {
        self.len = 0;
        self.grow(n + SLACK);
    }

    fn grow(&mut self, n: usize) {
        if self.x.len() < n {
            self.x.resize(n, 0);
            self.j.resize(n, 0);
            self.k.resize(n, 0);
            self.axis.resize(n, 0);
            self.at.resize(n, 0);
        }
    }

    /// Edges held.
    pub(crate) fn len(&self) -> usize {
        self.len
    }

    /// Edges `o .. o + n` (`n` at most [`LANES`]) as a batch for the vertex kernel.
    pub(crate) fn batch(&self, o: usize, n: usize) -> Batch {
        debug_assert!(n <= LANES && o + n <= self.len);
        let mut batch = Batch::new();
        for i in o..o + n {
            let (p, axis) = self.edge(i);
            batch.push(p, axis, self.at[i] as usize);
        }
        batch
    }

    /// Edge `i`: its first grid point and its axis.
    pub(crate) fn edge(&self, i: usize) -> ([usize; 3], usize) {
        (
            [self.x[i], self.j[i], self.k[i]].map(|v| v as usize),
            self.axis[i] as usize,
        )
    }

    /// Append one edge (the tests build lists this way).
    #[cfg(test)]
    pub(crate) fn push(&mut self, p: [usize; 3], axis: usize, at: usize) {
        self.grow(self.len + SLACK);
        let i = self.len;
        (self.x[i], self.j[i], self.k[i]) = (p[0] as i32, p[1] as i32, p[2] as i32);
        (self.axis[i], self.at[i]) = (axis as i32, at as u64);
        self.len += 1;
    }

    /// Append the edges of the set bits of `bits`: bit `b` is the edge from grid point
    /// `(x0 + b, j, k)` along `axis`, whose element index is `row_at + x0 + b`.
    ///
    /// # Safety
    /// The CPU must have AVX-512 F, BW and VBMI2.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512vbmi2")]
    pub(crate) unsafe fn push_word(
        &mut self,
        bits: u64,
        x0: usize,
        [j, k, axis]: [usize; 3],
        row_at: usize,
    ) {
        let n = bits.count_ones() as usize;
        let start = self.len;
        self.grow(start + SLACK);
        let iota: [u8; 64] = std::array::from_fn(|b| b as u8);
        let mut offsets = [0u8; 64];
        // SAFETY: both arrays hold 64 bytes, one vector.
        unsafe {
            let all = _mm512_loadu_si512(iota.as_ptr() as *const __m512i);
            let set = _mm512_maskz_compress_epi8(bits, all);
            _mm512_storeu_si512(offsets.as_mut_ptr() as *mut __m512i, set);
        }
        let x0v = _mm512_set1_epi32(x0 as i32);
        let at0 = _mm512_set1_epi64((row_at + x0) as i64);
        let row = [j, k, axis].map(|v| _mm512_set1_epi32(v as i32));
        for c in 0..n.div_ceil(16) {
            let at = start + 16 * c;
            // SAFETY: `at + 16 <= start + 64`, within the arrays (grown to `start + SLACK`
            // just now); `offsets` has 16 bytes from `16 c`.
            unsafe {
                let b = _mm_loadu_si128(offsets.as_ptr().add(16 * c) as *const __m128i);
                let off = _mm512_cvtepu8_epi32(b);
                let put = |v: &mut Vec<i32>, x: __m512i| {
                    _mm512_storeu_si512(v.as_mut_ptr().add(at) as *mut __m512i, x)
                };
                put(&mut self.x, _mm512_add_epi32(off, x0v));
                put(&mut self.j, row[0]);
                put(&mut self.k, row[1]);
                put(&mut self.axis, row[2]);
                let to = self.at.as_mut_ptr().add(at) as *mut __m512i;
                let lo = _mm512_cvtepu32_epi64(_mm512_castsi512_si256(off));
                let hi = _mm512_cvtepu32_epi64(_mm512_extracti64x4_epi64::<1>(off));
                _mm512_storeu_si512(to, _mm512_add_epi64(lo, at0));
                _mm512_storeu_si512(to.add(1), _mm512_add_epi64(hi, at0));
            }
        }
        self.len += n;
    }
}
