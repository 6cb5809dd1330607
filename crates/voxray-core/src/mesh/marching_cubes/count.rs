//! The first pass of marching cubes: per slab of cells, which voxels lie above the level (row
//! masks), which cells are mixed and their cases, and how many vertices and triangles the slab
//! adds; the masks, mixed words and cases are kept for the second pass.

use super::*;

impl<'g, 'a, T: Voxel> Ctx<'g, 'a, T> {
    /// The above-level masks of every row of grid planes `k_start..=k_end`.
    pub(super) fn plane_masks(&self, k_start: usize, k_end: usize) -> Mask {
        let ny = self.dims[1];
        let words = self.words();
        let mut masks: Mask = vec![0; (k_end + 1 - k_start) * ny * words];
        let mut flags = Vec::with_capacity(self.dims[0].next_multiple_of(64));
        for (r, out) in masks.chunks_mut(words).enumerate() {
            self.row_mask(r % ny, k_start + r / ny, &mut flags, out);
        }
        masks
    }

    /// Per word of a row, the bits of the cells `x` in range (`.0`) and of the grid points `x`
    /// in range (`.1`: one more, the cells' far corners).
    pub(super) fn keep(&self) -> (Mask, Mask) {
        let (c0, c1) = self.cells;
        let below = |x: usize, w: usize| -> u64 {
            let (lo, hi) = (64 * w, 64 * w + 64);
            if x <= lo {
                0
            } else if x >= hi {
                !0
            } else {
                (1u64 << (x - lo)) - 1
            }
        };
        let words = 0..self.words();
        (
            words
                .clone()
                .map(|w| below(c1[0], w) & !below(c0[0], w))
                .collect(),
            words
                .map(|w| below(c1[0] + 1, w) & !below(c0[0], w))
                .collect(),
        )
    }

    /// The crossed grid edges of a slab's planes (from [`Self::plane_masks`]) that cells in
    /// range use: every one of them holds a vertex.
    pub(super) fn edge_rows(&self, masks: &[u64], k_start: usize, k_end: usize) -> EdgeRows {
        let ny = self.dims[1];
        let words = self.words();
        let (c0, c1) = self.cells;
        let (keep_cells, keep_points) = self.keep();
        let planes = k_end + 1 - k_start;
        let (mut bits, first) = EDGE_ROWS.take();
        bits.clear();
        bits.resize((planes * ny * 2 + (planes - 1) * ny) * words, 0);
        let mut rows = EdgeRows {
            words,
            ny,
            planes,
            bits,
            first,
        };
        let mask = |pk: usize, j: usize| &masks[(pk * ny + j) * words..][..words];
        for pk in 0..planes {
            for j in c0[1]..=c1[1] {
                let m = mask(pk, j);
                let at = rows.xy(pk, j, 0) * words;
                for w in 0..words {
                    let next = m.get(w + 1).copied().unwrap_or(0);
                    rows.bits[at + w] = (m[w] ^ ((m[w] >> 1) | (next << 63))) & keep_cells[w];
                }
                if j < c1[1] {
                    let m2 = mask(pk, j + 1);
                    let at = rows.xy(pk, j, 1) * words;
                    for w in 0..words {
                        rows.bits[at + w] = (m[w] ^ m2[w]) & keep_points[w];
                    }
                }
                if pk + 1 < planes {
                    let m2 = mask(pk + 1, j);
                    let at = rows.z(pk, j) * words;
                    for w in 0..words {
                        rows.bits[at + w] = (m[w] ^ m2[w]) & keep_points[w];
                    }
                }
            }
        }
        rows
    }

    /// How many vertices [`Self::edge_rows`] finds on the edges a slab numbers (the x and y
    /// edges of its owned planes and its z edges), counted from the masks without building
    /// the rows: the same words, popcounted as they are made.
    pub(super) fn count_edges(&self, masks: &[u64], k_start: usize, k_end: usize) -> usize {
        let (ny, words) = (self.dims[1], self.words());
        let (c0, c1) = self.cells;
        let (keep_cells, keep_points) = self.keep();
        let planes = k_end + 1 - k_start;
        let owned = self.owned_planes(k_start, k_end);
        let mask = |pk: usize, j: usize| &masks[(pk * ny + j) * words..][..words];
        let ones = |a: &[u64], b: &[u64], keep: &[u64]| -> usize {
            (0..words)
                .map(|w| ((a[w] ^ b[w]) & keep[w]).count_ones() as usize)
                .sum()
        };
        let mut n = 0;
        for pk in 0..planes {
            for j in c0[1]..=c1[1] {
                let m = mask(pk, j);
                if pk < owned {
                    n += (0..words)
                        .map(|w| {
                            let next = m.get(w + 1).copied().unwrap_or(0);
                            ((m[w] ^ ((m[w] >> 1) | (next << 63))) & keep_cells[w]).count_ones()
                                as usize
                        })
                        .sum::<usize>();
                    if j < c1[1] {
                        n += ones(m, mask(pk, j + 1), &keep_points);
                    }
                }
                if pk + 1 < planes {
                    n += ones(m, mask(pk + 1, j), &keep_points);
                }
            }
        }
        n
    }

    /// Grid planes of a slab whose x and y edges it numbers: all but its last, which the
    /// next slab numbers first, unless there is no next slab.
    pub(super) fn owned_planes(&self, k_start: usize, k_end: usize) -> usize {
        k_end - k_start + (k_end == self.cells.1[2]) as usize
    }

    /// What slab `s` adds to the mesh, and each mixed cell's case for [`Self::fill`].
    pub(super) fn count(&self, s: usize) -> SlabCount {
        #[cfg(all(target_arch = "x86_64", feature = "simd"))]
        if self.kernels.popcnt() && self.wide {
            // SAFETY: `count_avx512` only needs the CPU features checked just now.
            return unsafe { self.count_avx512(s) };
        }
        if self.kernels.popcnt() {
            // SAFETY: `count_popcnt` only needs the CPU to have POPCNT, checked just now.
            return unsafe { self.count_popcnt(s) };
        }
        self.count_here::<false>(s)
    }

    /// [`Self::count`] compiled for POPCNT: numbering vertices by counting bits is a good
    /// part of the work, and the portable bit count takes a dozen instructions.
    ///
    /// # Safety
    /// The CPU must have POPCNT.
    #[target_feature(enable = "popcnt")]
    pub(super) unsafe fn count_popcnt(&self, s: usize) -> SlabCount {
        self.count_here::<false>(s)
    }

    /// [`Self::count`] with the cells' cases taken 64 at a time ([`cell_cases::cases64`]).
    ///
    /// # Safety
    /// The CPU must have POPCNT and what [`crate::cpu::has_avx512`] checks.
    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
    #[target_feature(enable = "popcnt,bmi2,avx512f,avx512bw,avx512vbmi,avx512vbmi2,gfni")]
    pub(super) unsafe fn count_avx512(&self, s: usize) -> SlabCount {
        self.count_here::<true>(s)
    }

    #[inline(always)]
    pub(super) fn count_here<const VECTOR: bool>(&self, s: usize) -> SlabCount {
        let (k_start, k_end) = self.layers(s);
        let masks = self.plane_masks(k_start, k_end);
        let edges = self.count_edges(&masks, k_start, k_end);
        let mut count = SlabCount {
            edges,
            centres: 0,
            triangles: 0,
            cases: Vec::new(),
            masks: Vec::new(),
            mixed: Vec::new(),
        };
        let ny = self.dims[1];
        let words = self.words();
        let (c0, c1) = self.cells;
        let keep = self.keep().0;
        let table = cell_counts_table();
        let mask = |j: usize, k: usize| &masks[((k - k_start) * ny + j) * words..][..words];
        let rows_of_cells = c1[1].saturating_sub(c0[1]);
        count.mixed = vec![0u64; (k_end - k_start) * rows_of_cells * words];
        let mut stored = count.mixed.chunks_exact_mut(words.max(1));
        let mut cases = [0u8; 64];
        for k in k_start..k_end {
            for j in c0[1]..c1[1] {
                let quad = [
                    mask(j, k),
                    mask(j + 1, k),
                    mask(j, k + 1),
                    mask(j + 1, k + 1),
                ];
                let Some(mixed) = stored.next() else {
                    unreachable!("a row of words per row of cells");
                };
                mixed_cells(quad, words, mixed);
                for w in 0..words {
                    mixed[w] &= keep[w];
                    let cells = mixed[w];
                    if cells == 0 {
                        continue;
                    }
                    let rows = cell_cases::corner_rows(quad, w);
                    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
                    if VECTOR {
                        // SAFETY: only `count_avx512` sets VECTOR, compiled for what
                        // `cases64` needs.
                        unsafe { cell_cases::cases64(&rows, cells, &mut cases) };
                    } else {
                        cell_cases::cases_portable(&rows, cells, &mut cases);
                    }
                    #[cfg(not(all(target_arch = "x86_64", feature = "simd")))]
                    cell_cases::cases_portable(&rows, cells, &mut cases);
                    let n = cells.count_ones() as usize;
                    // Room for the word's cells first, so that the pushes never grow the
                    // vector (a copy of each word's entries instead calls `memmove` per word).
                    count.cases.reserve(n);
                    for (m, &case) in cases[..n].iter().enumerate() {
                        let ambiguous = AMBIGUOUS[case as usize];
                        let mut joined = 0u8;
                        if ambiguous != 0 {
                            // The asymptotic decider on the faces with four crossings, for
                            // the cell of the m-th set bit (a rare case: found by skipping
                            // the bits before it).
                            let mut before = cells;
                            for _ in 0..m {
                                before &= before - 1;
                            }
                            let i = 64 * w + before.trailing_zeros() as usize;
                            joined = self.decide(ambiguous, [i, j, k]);
                        }
                        let index = surface_index(case, joined);
                        let [triangles, centres] = table[index as usize];
                        count.triangles += triangles as usize;
                        count.centres += centres as usize;
                        count.cases.push(index);
                    }
                }
            }
        }
        count.masks = masks;
        count
    }

    /// The asymptotic decider's verdicts on the ambiguous faces (`ambiguous`, bits by
    /// [`FACES`]) of cell `c`: bit `f` set when the above-level corners join across face `f`.
    pub(super) fn decide(&self, ambiguous: u8, [i, j, k]: [usize; 3]) -> u8 {
        let [nx, ny, _] = self.dims;
        let data = self.grid.data();
        let v: [f32; 8] = std::array::from_fn(|c| {
            let (y, z) = (j + (c >> 1 & 1), k + (c >> 2));
            data[(z * ny + y) * nx + i + (c & 1)].to_f32()
        });
        let mut joined = 0u8;
        for (f, face) in FACES.iter().enumerate() {
            if ambiguous & (1 << f) != 0 {
                // The two cells of a face list its corners in opposite senses (b and d swap);
                // both forms below are symmetric in b and d, so they decide alike to the last
                // bit.
                let [a, b, c, d] = face.map(|c| v[c] as f64);
                let denom = (a + c) - (b + d);
                if denom != 0.0 && (a * c - b * d) / denom > self.level as f64 {
                    joined |= 1 << f;
                }
            }
        }
        joined
    }
}
