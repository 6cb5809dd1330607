//! The second pass of marching cubes: each slab writes its vertices (every crossed grid edge
//! once, numbered by its place among the crossed edges) and its cells' triangles straight into
//! its piece of the output.

use super::*;

impl<'g, 'a, T: Voxel> Ctx<'g, 'a, T> {
    /// The vertex on the edge from `p` along `axis` into slot `o` of `out` (and its id,
    /// when ids are wanted).
    #[inline(always)]
    pub(super) fn put_vertex(&self, p: [usize; 3], axis: usize, o: usize, out: &mut SlabOut<'_>) {
        let (pos, nrm) = self.vertex(p, axis);
        out.vertices[o].write(pos);
        out.normals[o].write(nrm);
        if let Some(slot) = out.ids.get_mut(o) {
            slot.write(self.edge_id(p, axis));
        }
    }

    /// The triangles of a cell whose surface the quick form does not hold (more than four
    /// triangles, or loops with centre vertices, which it places), from slot `t` of
    /// `out.triangles`; centres go from vertex slot `edges + centre_no` on (numbered from
    /// `first`). Rare, so kept out of the cell loop.
    #[inline(never)]
    pub(super) fn put_surface(
        &self,
        cell: Cell<'_>,
        edges: usize,
        first: u32,
        out: &mut SlabOut<'_>,
        t: &mut usize,
        centre_no: &mut usize,
    ) {
        let Cell {
            at: [i, j, k],
            surface,
            mut ids,
        } = cell;
        if surface.centres > 0 {
            let mut c = CENTRE as usize;
            let mut start = 0;
            for lp in &surface.loops {
                let n = lp.n as usize;
                start += n;
                if lp.apex.is_some() {
                    continue;
                }
                // A centre vertex: the mean of the loop's vertices and of their normals.
                let (mut pos, mut nrm) = (DVec3::ZERO, DVec3::ZERO);
                for &(lo, axis) in &surface.edges()[start - n..start] {
                    let off = CORNER[lo as usize];
                    let (v, m) = self.vertex([i + off[0], j + off[1], k + off[2]], axis as usize);
                    pos += DVec3::from_array(v);
                    nrm += DVec3::from_array(m.map(|x| x as f64));
                }
                let slot = edges + *centre_no;
                out.vertices[slot].write((pos / n as f64).to_array());
                out.normals[slot].write(nrm.normalize_or_zero().as_vec3().to_array());
                if let Some(id) = out.ids.get_mut(slot) {
                    id.write(self.centre_id([i, j, k], lp.id as usize));
                }
                ids[c] = first + slot as u32;
                c += 1;
                *centre_no += 1;
            }
        }
        for tri in surface.tris() {
            out.triangles[*t].write(tri.map(|e| ids[e as usize & 15]));
            *t += 1;
        }
    }

    /// The slab's crossed edges that it numbers, in order (this thread's list, taken from
    /// [`EDGE_LIST`]; put it back when done).
    ///
    /// # Safety
    /// The CPU must have AVX-512 F, BW and VBMI2.
    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
    #[target_feature(enable = "avx512f,avx512bw,avx512vbmi2")]
    pub(super) unsafe fn list_edges(
        &self,
        rows: &EdgeRows,
        owned: usize,
        k_start: usize,
        edges: usize,
    ) -> EdgeList {
        let [nx, ny, _] = self.dims;
        let words = rows.words;
        let mut list = EDGE_LIST.take();
        list.reset(edges);
        let mut row = |r: usize, j: usize, k: usize, axis: usize| {
            let row_at = (k * ny + j) * nx;
            for (w, &bits) in rows.bits[r * words..][..words].iter().enumerate() {
                if bits != 0 {
                    // SAFETY: the caller has the CPU features.
                    unsafe { list.push_word(bits, 64 * w, [j, k, axis], row_at) };
                }
            }
        };
        // The numbering's order: owned planes' x and y edge rows, then z edge rows.
        for pk in 0..owned {
            for j in 0..ny {
                for axis in 0..2 {
                    row(rows.xy(pk, j, axis), j, k_start + pk, axis);
                }
            }
        }
        for lk in 0..rows.planes - 1 {
            for j in 0..ny {
                row(rows.z(lk, j), j, k_start + lk, 2);
            }
        }
        list
    }

    /// The batch's vertices into slots `o..` of `out`, emptying it; returns the slot after.
    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
    #[inline(always)]
    pub(super) fn put_batch(
        &self,
        m: &EdgeMaths<'_, T>,
        batch: &mut Batch,
        o: usize,
        out: &mut SlabOut<'_>,
    ) -> usize {
        let n = batch.n;
        if n == 0 {
            return o;
        }
        let slots = VertexSlots {
            positions: &mut out.vertices[o..o + n],
            normals: &mut out.normals[o..o + n],
        };
        // SAFETY: `maths` is only made where AVX2 is available and the kernel is usable.
        if unsafe { m.vertices8(batch, slots) } {
            for (l, (p, axis)) in batch.edges().enumerate() {
                if let Some(slot) = out.ids.get_mut(o + l) {
                    slot.write(self.edge_id(p, axis));
                }
            }
        } else {
            for (l, (p, axis)) in batch.edges().enumerate() {
                self.put_vertex(p, axis, o + l, out);
            }
        }
        batch.n = 0;
        o + n
    }

    /// Write slab `s`'s vertices and triangles into `out`, numbering its vertices from
    /// `firsts[0]`; the next slab's vertices start at `firsts[1]`.
    ///
    /// A slab's vertices are, in order: the crossed x and y edges of its owned planes (plane
    /// by plane, row by row, a row's x edges before its y edges, each in order of x), the
    /// crossed z edges (layer by layer, row by row), then the centres of its loops that have
    /// one, in cell order. Every slot of `out` is written once; this asserts as much.
    pub(super) fn fill(&self, s: usize, count: &SlabCount, firsts: [u32; 2], out: SlabOut<'_>) {
        #[cfg(all(target_arch = "x86_64", feature = "simd"))]
        if self.kernels.popcnt() && self.wide {
            // SAFETY: `fill_avx512` only needs the CPU features checked just now.
            return unsafe { self.fill_avx512(s, count, firsts, out) };
        }
        if self.kernels.popcnt() {
            // SAFETY: `fill_popcnt` only needs the CPU to have POPCNT, checked just now.
            return unsafe { self.fill_popcnt(s, count, firsts, out) };
        }
        self.fill_here::<false>(s, count, firsts, out)
    }

    /// [`Self::fill`] compiled for POPCNT (see [`Self::count_popcnt`]).
    ///
    /// # Safety
    /// The CPU must have POPCNT.
    #[target_feature(enable = "popcnt")]
    pub(super) unsafe fn fill_popcnt(
        &self,
        s: usize,
        count: &SlabCount,
        firsts: [u32; 2],
        out: SlabOut<'_>,
    ) {
        self.fill_here::<false>(s, count, firsts, out)
    }

    /// [`Self::fill`] with the cells' vertex numbers and triangles taken by [`edge_ids`].
    ///
    /// # Safety
    /// The CPU must have POPCNT and what [`crate::cpu::has_avx512`] checks.
    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
    #[target_feature(enable = "popcnt,avx2,avx512f,avx512bw,avx512dq,avx512vbmi2,avx512vpopcntdq")]
    pub(super) unsafe fn fill_avx512(
        &self,
        s: usize,
        count: &SlabCount,
        firsts: [u32; 2],
        out: SlabOut<'_>,
    ) {
        self.fill_here::<true>(s, count, firsts, out)
    }

    #[inline(always)]
    pub(super) fn fill_here<const VECTOR: bool>(
        &self,
        s: usize,
        count: &SlabCount,
        firsts: [u32; 2],
        out: SlabOut<'_>,
    ) {
        let (k_start, k_end) = self.layers(s);
        let masks = &count.masks;
        let mut rows = self.edge_rows(masks, k_start, k_end);
        let owned = self.owned_planes(k_start, k_end);
        rows.number(owned, firsts);
        let words = rows.words;
        let mut out = out;
        let mut o = 0;
        // Owned x and y edge rows, then z edge rows: the numbering's order.
        let owned_rows = (0..rows.xy(owned, 0, 0)).chain(rows.z(0, 0)..rows.z(rows.planes - 1, 0));
        // Integer voxels only: a NaN would not come through the vector clamp as it does
        // through the scalar one.
        #[cfg(all(target_arch = "x86_64", feature = "simd"))]
        let maths = self
            .kernels
            .avx2()
            .then(|| self.edge_maths())
            .filter(|m| m.usable());
        let [nx, ny, nz] = self.dims;
        #[cfg(all(target_arch = "x86_64", feature = "simd"))]
        let mut batch = Batch::new();

        // With AVX-512: the edges listed first, then their vertices eight at a time.
        #[cfg(all(target_arch = "x86_64", feature = "simd"))]
        let listed = if let (true, Some(m)) = (VECTOR, &maths) {
            // SAFETY: only `fill_avx512` sets VECTOR, compiled for what `list_edges` needs.
            let list = unsafe { self.list_edges(&rows, owned, k_start, count.edges) };
            let n = list.len();
            while o < n {
                let mut batch = list.batch(o, (n - o).min(LANES));
                o = self.put_batch(m, &mut batch, o, &mut out);
            }
            EDGE_LIST.set(list);
            true
        } else {
            false
        };
        #[cfg(not(all(target_arch = "x86_64", feature = "simd")))]
        let listed = false;
        // Otherwise edge by edge, in batches of eight with AVX2.
        for r in owned_rows.filter(|_| !listed) {
            let (pk, j, axis) = rows.whose(r);
            let k = k_start + pk;
            let row = &rows.bits[r * words..][..words];
            // The interior edges of the row (both neighbours on every axis at both ends) are
            // those of an interior row away from its two ends.
            let (dy, dz) = ((axis == 1) as usize, (axis == 2) as usize);
            let inner_row = j > 0 && k > 0 && j + 1 + dy < ny && k + 1 + dz < nz;
            let x_end = nx.saturating_sub(1 + (axis == 0) as usize);
            let row_at = (k * ny + j) * nx;
            #[cfg(all(target_arch = "x86_64", feature = "simd"))]
            if axis != 1 {
                self.prefetch_row(j + 4, k + 1 + dz);
            }
            for (w, &word) in row.iter().enumerate() {
                let mut bits = word;
                while bits != 0 {
                    let x = 64 * w + bits.trailing_zeros() as usize;
                    bits &= bits - 1;
                    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
                    if let Some(m) = &maths {
                        // Interior vertices eight at a time, in order, across rows.
                        if inner_row && x > 0 && x < x_end {
                            if batch.push([x, j, k], axis, row_at + x) {
                                o = self.put_batch(m, &mut batch, o, &mut out);
                            }
                            continue;
                        }
                        o = self.put_batch(m, &mut batch, o, &mut out);
                    }
                    self.put_vertex([x, j, k], axis, o, &mut out);
                    o += 1;
                }
            }
        }
        #[cfg(all(target_arch = "x86_64", feature = "simd"))]
        if let Some(m) = &maths {
            o = self.put_batch(m, &mut batch, o, &mut out);
        }
        assert_eq!(o, count.edges, "edge vertices as counted");
        let mut centre_no = 0usize;
        let mut t = 0;
        let mut case_no = 0;
        let (surfaces, quick) = (all_surfaces(), quick_surfaces());
        let (c0, c1) = self.cells;
        let (mut j, mut k) = (c0[1], k_start);
        for row_words in count.mixed.chunks_exact(words) {
            let (jj, kk) = (j, k);
            j += 1;
            if j == c1[1] {
                (j, k) = (c0[1], k + 1);
            }
            if row_words.iter().all(|&w| w == 0) {
                continue;
            }
            let (j, k) = (jj, kk);
            // Per cell edge, where its bit row starts, for this row of cells.
            let edge_rows: [usize; 12] = std::array::from_fn(|e| {
                let (lo, axis) = EDGES[e];
                let off = CORNER[lo as usize];
                let r = match axis {
                    2 => rows.z(k - k_start, j + off[1]),
                    a => rows.xy(k + off[2] - k_start, j + off[1], a as usize),
                };
                debug_assert_eq!(off[0], EDGE_DX[e]);
                r * words
            });
            for (w, &cells) in row_words.iter().enumerate() {
                if cells == 0 {
                    continue;
                }
                // With AVX-512: the edge rows' words at this word, for all its cells.
                #[cfg(all(target_arch = "x86_64", feature = "simd"))]
                let word_rows = VECTOR.then(|| {
                    // SAFETY: only `fill_avx512` sets VECTOR, compiled for AVX-512 F.
                    unsafe { edge_ids::WordRows::load(&edge_rows, w, &rows.bits, &rows.first) }
                });
                let mut bits = cells;
                while bits != 0 {
                    let b = bits.trailing_zeros();
                    bits &= bits - 1;
                    let i = 64 * w + b as usize;
                    let code = count.cases[case_no] as usize;
                    case_no += 1;
                    let q = &quick[code];
                    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
                    if let Some(r) = &word_rows {
                        if b < 63 && q.suffices() && t + 4 <= out.triangles.len() {
                            // SAFETY: as above (and VPOPCNTDQ); slots `t .. t + 4` exist,
                            // checked just now: twelve u32.
                            unsafe {
                                let at = out.triangles[t..].as_mut_ptr() as *mut u32;
                                edge_ids::write_triangles(q, r.ids(b), at);
                            }
                            t += q.triangles as usize;
                            continue;
                        }
                    }
                    // The numbers of all twelve edges' vertices (the uncrossed ones' are not
                    // used): a fixed amount of work, where taking only the crossed edges
                    // would branch on the case. Edges at x `i` and at `i + 1` find theirs in
                    // these words, below these bits.
                    let word = [i / 64, (i + 1) / 64];
                    let below = [(1u64 << (i % 64)) - 1, (1u64 << ((i + 1) % 64)) - 1];
                    let mut ids = [0u32; CENTRE as usize + 4];
                    for (e, id) in ids.iter_mut().take(12).enumerate() {
                        let at = edge_rows[e] + word[EDGE_DX[e]];
                        *id = rows.first[at] + (rows.bits[at] & below[EDGE_DX[e]]).count_ones();
                    }
                    if q.suffices() && t + 4 <= out.triangles.len() {
                        // Four triangles whatever the count (those past it are overwritten by
                        // the next cell's, or never counted): no branch on the case's
                        // triangle count.
                        for (slot, tri) in out.triangles[t..t + 4].iter_mut().zip(&q.tris) {
                            slot.write(tri.map(|e| ids[e as usize & 15]));
                        }
                        t += q.triangles as usize;
                        continue;
                    }
                    let cell = Cell {
                        at: [i, j, k],
                        surface: &surfaces[code],
                        ids,
                    };
                    self.put_surface(
                        cell,
                        count.edges,
                        firsts[0],
                        &mut out,
                        &mut t,
                        &mut centre_no,
                    );
                }
            }
        }
        assert_eq!(case_no, count.cases.len(), "mixed cells as counted");
        assert_eq!(
            count.edges + centre_no,
            out.vertices.len(),
            "a slab fills its vertices"
        );
        assert_eq!(out.normals.len(), out.vertices.len(), "normal per vertex");
        assert!(
            out.ids.is_empty() || out.ids.len() == out.vertices.len(),
            "ids for all or none"
        );
        assert_eq!(t, out.triangles.len(), "a slab fills its triangles");
    }
}
