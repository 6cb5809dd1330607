//! Marching cubes with the asymptotic decider on faces, built so that the surface is watertight.
//!
//! A cell's surface is assembled from its faces rather than taken from a hand-written case
//! table: on each of the six faces the level's crossings are joined by segments, and the
//! segments chain into closed loops that are triangulated as fans. The assembly depends only
//! on the corners' signs and the decider's verdicts on the ambiguous faces, so it runs once per
//! such combination, into a table built on first use, and cells look it up. A face with four crossings (two diagonal
//! corners above the level) is resolved by the asymptotic decider: the bilinear interpolant's
//! saddle value says whether the above-level corners connect across the face. The decision
//! depends on the face's four values only, so the two cells sharing a face draw the same
//! segments; since every edge crossing is one vertex shared by all cells around the edge, the
//! mesh of a closed surface has every edge in exactly two triangles. Loops are fanned from a
//! vertex whose chords avoid lying on a cell face (the neighbour might draw the same chord);
//! a loop without such a vertex gets a centre vertex of its own.
//!
//! Orientation: each face is walked counterclockwise as seen from outside its cell, and every
//! segment runs from where the boundary leaves the above-level region to where it enters it.
//! Neighbouring cells walk a shared face in opposite senses, so the whole mesh is consistently
//! oriented; triangles face the side of lower values, where the normals point too.
//!
//! Two passes over slabs of cells along z, each in parallel (rayon's dynamic scheduling), in
//! the manner of Flying Edges (Schroeder et al. 2015): the first finds, per grid row, which
//! voxels lie above the level (bit masks, `row_mask.rs`), which cells are mixed and their
//! cases, and counts each slab's vertices and triangles; after a prefix sum over the slabs,
//! the second writes each slab's vertices and triangles straight into its piece of the output.
//! Every crossed grid edge is one vertex, numbered by its place among the crossed edges: a
//! slab's x and y edges plane by plane and row by row (the last plane belongs to the next
//! slab), then its z edges, then its loop centres. A cell finds an edge's vertex as the first
//! number of the edge's row and word plus the set bits before it, so no table of vertices is
//! kept and nothing is joined afterwards. The numbering depends on the data only, so the mesh
//! does not depend on the thread count.
//!
//! The first pass keeps the slab's masks, the words of its mixed cells and their cases for the
//! second. Where the CPU has AVX-512 with GFNI, a word of 64 cells' cases is one bit transpose
//! (`cell_cases.rs`), a cell's twelve vertex numbers and triangles a few vector operations
//! (`edge_ids.rs`), and the slab's crossed edges are listed first, then their vertices made
//! sixteen at a time (`edge_list.rs`); the mesh is the same to the bit either way.
//!
//! The cell tables are in `cell_surface.rs`.

#[cfg(all(target_arch = "x86_64", feature = "simd"))]
use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
use std::mem::MaybeUninit;

use glam::{DMat3, DVec3, Mat3, Vec3};
use rayon::prelude::*;

use crate::error::{ensure_param, Result};
use crate::exec::{Exec, Kernels};
use crate::mesh::cell_surface::{
    all_surfaces, cell_counts_table, quick_surfaces, surface_index, CellSurface, AMBIGUOUS, CENTRE,
    CORNER, EDGES, EDGE_DX, FACES,
};
#[cfg(all(target_arch = "x86_64", feature = "simd"))]
use crate::mesh::edge_list::{EdgeList, WIDE};
#[cfg(all(target_arch = "x86_64", feature = "simd"))]
use crate::mesh::edge_vertices::{Batch, EdgeMaths, VertexSlots};
use crate::mesh::{cell_cases, edge_ids, row_mask, Mesh};
use crate::volume::{Geometry, Grid, Voxel};

/// Options of [`isosurface`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IsoSettings {
    /// The level; corners with values above it are inside.
    pub level: f32,
    /// Kernels and threads (the mesh is the same to the bit whatever they are).
    pub exec: Exec,
}

const SLAB: usize = 8;

/// Extract the surface where `grid` crosses `settings.level`, in world coordinates.
pub fn isosurface<T: Voxel>(
    grid: &Grid<'_, T>,
    geometry: &Geometry,
    settings: &IsoSettings,
) -> Result<Mesh> {
    ensure_param!(
        settings.level.is_finite(),
        "level",
        "must be finite, got {}",
        settings.level
    );
    settings.exec.validate()?;
    let d = grid.dims();
    if d.iter().any(|&n| n < 2) {
        return Ok(Mesh::default());
    }
    let cells = ([0; 3], [d[0] - 1, d[1] - 1, d[2] - 1]);
    let ctx = Ctx {
        want_ids: false,
        ..Ctx::new(
            grid,
            geometry,
            settings.level,
            [0; 3],
            d,
            cells,
            settings.exec.kernels,
        )
    };
    Ok(ctx.run(&settings.exec)?.0)
}

/// Seconds each of [`isosurface`]'s slabs of cells takes when run alone, in slab order, on
/// the calling thread: what the benchmark's load-balance report schedules.
#[doc(hidden)]
pub fn isosurface_slab_times<T: Voxel>(grid: &Grid<'_, T>, level: f32) -> Vec<f64> {
    let d = grid.dims();
    if d.iter().any(|&n| n < 2) || !level.is_finite() {
        return Vec::new();
    }
    let cells = ([0; 3], [d[0] - 1, d[1] - 1, d[2] - 1]);
    Ctx::new(
        grid,
        &Geometry::default(),
        level,
        [0; 3],
        d,
        cells,
        Kernels::Auto,
    )
    .slab_times()
}

/// The surface in the cells of voxels `[lo, hi)` (global index; the cell of voxel `i` spans
/// voxels `i` and `i + 1`) of a volume of `global_dims`, from `grid`, whose voxel `(0, 0, 0)`
/// is global voxel `offset`. Returns the mesh and, per vertex, its global id (the grid edge
/// it lies on, or its cell for a loop centre): bricks' meshes weld by these ids into the
/// whole volume's mesh. Vertices on a brick face carry the same position and normal in both
/// bricks, which needs `grid` to hold one voxel below `lo` and two beyond `hi` (where the
/// volume has them), for the gradients.
pub fn isosurface_brick<T: Voxel>(
    grid: &Grid<'_, T>,
    geometry: &Geometry,
    settings: &IsoSettings,
    offset: [usize; 3],
    lo: [usize; 3],
    hi: [usize; 3],
    global_dims: [usize; 3],
) -> Result<(Mesh, Vec<u64>)> {
    ensure_param!(
        settings.level.is_finite(),
        "level",
        "must be finite, got {}",
        settings.level
    );
    let d = grid.dims();
    for a in 0..3 {
        let end = offset[a] + d[a];
        let ok = lo[a] < hi[a]
            && hi[a] <= global_dims[a]
            && end <= global_dims[a]
            && offset[a] <= lo[a].saturating_sub(1)
            && end >= (hi[a] + 2).min(global_dims[a]);
        ensure_param!(
            ok,
            "brick",
            "axis {a}: cells of voxels [{}, {}) need data [{}, {}) within {}, got [{}, {end})",
            lo[a],
            hi[a],
            lo[a].saturating_sub(1),
            (hi[a] + 2).min(global_dims[a]),
            global_dims[a],
            offset[a]
        );
    }
    if global_dims.iter().any(|&n| n < 2) {
        return Ok((Mesh::default(), Vec::new()));
    }
    // Owned cells, local: the last global cell is n - 2.
    let c_lo = [0, 1, 2].map(|a| lo[a] - offset[a]);
    let c_hi = [0, 1, 2].map(|a| hi[a].min(global_dims[a] - 1) - offset[a]);
    if (0..3).any(|a| c_lo[a] >= c_hi[a]) {
        return Ok((Mesh::default(), Vec::new()));
    }
    let ctx = Ctx::new(
        grid,
        geometry,
        settings.level,
        offset,
        global_dims,
        (c_lo, c_hi),
        settings.exec.kernels,
    );
    ctx.run(&settings.exec)
}

/// Bit `i` of a row mask: voxel `i` of the row lies above the level (a NaN does not).
type Mask = Vec<u64>;

/// The cells `x` of a row of cells whose eight corners are not all on one side, as a bit
/// mask, from the masks of the four voxel rows around it: a cell is uniform when voxel
/// columns `x` and `x + 1` are both above in all four rows, or both below in all four.
fn mixed_cells(rows: [&[u64]; 4], words: usize, out: &mut [u64]) {
    for w in 0..words {
        let word = |r: &[u64], w: usize| r.get(w).copied().unwrap_or(0);
        let all = |w: usize| rows.iter().fold(!0u64, |m, r| m & word(r, w));
        let any = |w: usize| rows.iter().fold(0u64, |m, r| m | word(r, w));
        let (up, up_next) = (all(w), all(w + 1));
        let (down, down_next) = (!any(w), !any(w + 1));
        // Bit i of `next(x)`: bit i + 1 of the row (the top bit from the next word).
        let next = |x: u64, nx: u64| (x >> 1) | (nx << 63);
        out[w] = !((up & next(up, up_next)) | (down & next(down, down_next)));
    }
}

/// `data` cut into consecutive pieces of the given lengths.
fn split_by<'a, T>(mut data: &'a mut [T], lengths: &[usize]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(lengths.len());
    for &n in lengths {
        let (head, tail) = std::mem::take(&mut data).split_at_mut(n);
        out.push(head);
        data = tail;
    }
    out
}

struct Ctx<'g, 'a, T> {
    grid: &'g Grid<'a, T>,
    level: f32,
    dims: [usize; 3],
    /// Global index of the grid's voxel `(0, 0, 0)`, and the global grid size (for ids).
    offset: [usize; 3],
    global: [usize; 3],
    /// The cells to mesh, local `[lo, hi)` per axis.
    cells: ([usize; 3], [usize; 3]),
    to_world: DMat3,
    origin: DVec3,
    /// Gradient in index units to world units: direction * diag(1 / spacing), in f32 as the
    /// normals are.
    grad_to_world: Mat3,
    /// Whether the caller wants each vertex's global id (bricks weld by them).
    want_ids: bool,
    /// Which vector kernels may run (the tests also mesh without them, to compare).
    kernels: Kernels,
    /// Whether the AVX-512 kernels run.
    wide: bool,
}

impl<'g, 'a, T: Voxel> Ctx<'g, 'a, T> {
    fn new(
        grid: &'g Grid<'a, T>,
        g: &Geometry,
        level: f32,
        offset: [usize; 3],
        global: [usize; 3],
        cells: ([usize; 3], [usize; 3]),
        kernels: Kernels,
    ) -> Self {
        let dir = DMat3::from_cols_array_2d(&g.direction);
        let inv_s = DMat3::from_diagonal(DVec3::from_array(g.spacing).recip());
        Ctx {
            grid,
            level,
            dims: grid.dims(),
            offset,
            global,
            cells,
            to_world: g.index_to_world_linear(),
            origin: DVec3::from_array(g.origin),
            grad_to_world: (dir * inv_s).as_mat3(),
            want_ids: true,
            kernels,
            wide: kernels.avx512(),
        }
    }

    /// Mesh the cells in slabs along z: count each slab's vertices and triangles, then fill
    /// each slab's piece of the output, both in parallel.
    fn run(&self, exec: &Exec) -> Result<(Mesh, Vec<u64>)> {
        exec.run(|| {
            let slabs = (self.cells.1[2] - self.cells.0[2]).div_ceil(SLAB);
            // One task per slab: rayon otherwise hands each worker a contiguous half and
            // splits further only when a worker runs dry, which leaves a dense block of slabs
            // (bonsai's lowest eighth holds most of its surface) to one worker.
            let counts: Vec<SlabCount> = (0..slabs)
                .into_par_iter()
                .with_max_len(1)
                .map(|s| self.count(s))
                .collect();
            self.fill_all(&counts)
        })?
    }

    /// The mesh from the slabs' counts, each slab writing its own piece of the output.
    fn fill_all(&self, counts: &[SlabCount]) -> Result<(Mesh, Vec<u64>)> {
        let vertex_counts: Vec<usize> = counts.iter().map(|c| c.edges + c.centres).collect();
        let tri_counts: Vec<usize> = counts.iter().map(|c| c.triangles).collect();
        let total: usize = vertex_counts.iter().sum();
        let n_tri: usize = tri_counts.iter().sum();
        if total > u32::MAX as usize {
            return Err(crate::error::Error::Limit(format!(
                "the mesh would have {total} vertices, more than 32-bit indices can number"
            )));
        }
        let firsts: Vec<u32> = vertex_counts
            .iter()
            .scan(0usize, |n, &c| {
                *n += c;
                Some((*n - c) as u32)
            })
            .chain(std::iter::once(total as u32))
            .collect();
        // Written once, in parallel, into uninitialised memory: zeroing it first would be a
        // serial pass as long as the filling (the allocator reuses freed memory, which must
        // then be cleared).
        let mut vertices: Vec<[f64; 3]> = Vec::with_capacity(total);
        let mut normals: Vec<[f32; 3]> = Vec::with_capacity(total);
        let mut ids: Vec<u64> = Vec::with_capacity(if self.want_ids { total } else { 0 });
        let mut triangles: Vec<[u32; 3]> = Vec::with_capacity(n_tri);
        let id_counts = if self.want_ids {
            vertex_counts.clone()
        } else {
            vec![0; counts.len()]
        };
        let pieces: Vec<_> = split_by(&mut vertices.spare_capacity_mut()[..total], &vertex_counts)
            .into_iter()
            .zip(split_by(
                &mut normals.spare_capacity_mut()[..total],
                &vertex_counts,
            ))
            .zip(split_by(&mut ids.spare_capacity_mut()[..], &id_counts))
            .zip(split_by(
                &mut triangles.spare_capacity_mut()[..n_tri],
                &tri_counts,
            ))
            .enumerate()
            .map(|(s, (((vertices, normals), ids), triangles))| {
                (
                    s,
                    SlabOut {
                        vertices,
                        normals,
                        ids,
                        triangles,
                    },
                )
            })
            .collect();
        pieces.into_par_iter().with_max_len(1).for_each(|(s, out)| {
            let firsts = [firsts[s], firsts[s + 1]];
            self.fill(s, &counts[s], firsts, out)
        });
        // SAFETY: the pieces tile the first `total` (vertices, normals, and ids when wanted)
        // and `n_tri` (triangles) slots of the spare capacity, and `fill` writes every slot of
        // its piece, which it asserts before returning (a failed assertion panics out of the
        // parallel loop above, before this point). So every slot below the new lengths is
        // initialised. Exercised by every marching-cubes test.
        unsafe {
            vertices.set_len(total);
            normals.set_len(total);
            ids.set_len(if self.want_ids { total } else { 0 });
            triangles.set_len(n_tri);
        }
        let mesh = Mesh {
            vertices,
            normals,
            triangles,
        };
        Ok((mesh, ids))
    }

    /// Seconds each slab takes on its own (counting and filling), in order, for the
    /// load-balance report.
    fn slab_times(&self) -> Vec<f64> {
        let slabs = (self.cells.1[2] - self.cells.0[2]).div_ceil(SLAB);
        (0..slabs)
            .map(|s| {
                let t = std::time::Instant::now();
                let count = self.count(s);
                let nv = count.edges + count.centres;
                let mut v = Vec::with_capacity(nv);
                let mut n = Vec::with_capacity(nv);
                let mut ids = Vec::with_capacity(if self.want_ids { nv } else { 0 });
                let mut tri = Vec::with_capacity(count.triangles);
                let out = SlabOut {
                    vertices: &mut v.spare_capacity_mut()[..nv],
                    normals: &mut n.spare_capacity_mut()[..nv],
                    ids: &mut ids.spare_capacity_mut()[..if self.want_ids { nv } else { 0 }],
                    triangles: &mut tri.spare_capacity_mut()[..count.triangles],
                };
                // The next slab's first id only shifts the ids this slab refers to.
                self.fill(s, &count, [0, nv as u32], out);
                t.elapsed().as_secs_f64()
            })
            .collect()
    }

    /// Central-difference gradient at a grid point in index units, one-sided at the border.
    fn gradient(&self, p: [usize; 3]) -> Vec3 {
        let data = self.grid.data();
        let stride = [1, self.dims[0], self.dims[0] * self.dims[1]];
        let at = p[0] + p[1] * stride[1] + p[2] * stride[2];
        let mut g = [0.0f32; 3];
        for a in 0..3 {
            let lo = if p[a] > 0 { at - stride[a] } else { at };
            let hi = if p[a] + 1 < self.dims[a] {
                at + stride[a]
            } else {
                at
            };
            let span = (p[a] + 1).min(self.dims[a] - 1) - p[a].saturating_sub(1);
            if span > 0 {
                g[a] = (data[hi].to_f32() - data[lo].to_f32()) / span as f32;
            }
        }
        Vec3::from_array(g)
    }

    /// The vertex where the level crosses the edge from grid point `p` along `axis`: linear
    /// between the two values, with the two ends' gradients blended alike for the normal.
    /// The fraction and the normal are taken in f32: the fraction's rounding moves the
    /// vertex by well under a millionth of a voxel, and the normal is stored in f32 anyway.
    #[inline]
    fn vertex(&self, p: [usize; 3], axis: usize) -> ([f64; 3], [f32; 3]) {
        let [nx, ny, nz] = self.dims;
        let stride = [1, nx, nx * ny];
        let data = self.grid.data();
        let at = p[0] + p[1] * nx + p[2] * stride[2];
        let at_q = at + stride[axis];
        let (a, b) = (data[at].to_f32(), data[at_q].to_f32());
        let t = ((self.level - a) / (b - a)).clamp(0.0, 1.0);
        let o = self.offset;
        let mut idx = DVec3::new(
            (p[0] + o[0]) as f64,
            (p[1] + o[1]) as f64,
            (p[2] + o[2]) as f64,
        );
        idx[axis] += t as f64;
        let pos = self.origin + self.to_world * idx;
        let mut q = p;
        q[axis] += 1;
        let interior =
            p[0] > 0 && p[1] > 0 && p[2] > 0 && q[0] + 1 < nx && q[1] + 1 < ny && q[2] + 1 < nz;
        let g = if interior {
            // Both neighbours on every axis, for both ends: halving the blend of the two
            // differences gives the bits that blending the halves (the border path) gives.
            (central_difference(data, at, stride) * (1.0 - t)
                + central_difference(data, at_q, stride) * t)
                * 0.5
        } else {
            self.gradient(p) * (1.0 - t) + self.gradient(q) * t
        };
        let g = self.grad_to_world * g;
        let len2 = g.length_squared();
        let n = if len2 > 0.0 {
            g * (-1.0 / len2.sqrt())
        } else {
            Vec3::ZERO
        };
        (pos.to_array(), n.to_array())
    }

    /// Ask for grid row `(j, k)` to be brought into the cache, if the grid has it: the rows
    /// of the plane ahead, which the vertex kernel's gathers reach first (the rows behind them
    /// were read for the rows before), a couple of rows before they are needed. Without it
    /// those gathers waited on memory: they were half the vertex kernel's time.
    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
    #[inline(always)]
    fn prefetch_row(&self, j: usize, k: usize) {
        let [nx, ny, nz] = self.dims;
        if j >= ny || k >= nz {
            return;
        }
        let row = &self.grid.data()[(k * ny + j) * nx..][..nx];
        let from = row.as_ptr() as *const i8;
        for line in (0..std::mem::size_of_val(row)).step_by(64) {
            // SAFETY: a prefetch never faults and reads nothing architecturally; the address
            // lies inside the row besides.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(from.wrapping_add(line)) };
        }
    }

    /// The inputs of the vector vertex kernel.
    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
    fn edge_maths(&self) -> EdgeMaths<'_, T> {
        EdgeMaths {
            data: self.grid.data(),
            dims: self.dims,
            level: self.level,
            offset: self.offset,
            origin: self.origin,
            to_world: self.to_world,
            grad_to_world: self.grad_to_world,
        }
    }

    /// The above-level mask of grid row `(j, k)` into `out` (`nx.div_ceil(64)` words), with
    /// `flags` as scratch.
    fn row_mask(&self, j: usize, k: usize, flags: &mut Vec<u8>, out: &mut [u64]) {
        let [nx, ny, _] = self.dims;
        let row = &self.grid.data()[(k * ny + j) * nx..][..nx];
        row_mask::above(row, self.level, self.kernels.avx2(), flags, out);
    }

    /// An id for the centre vertex of loop `n` of local cell `c`, apart from every edge id.
    fn centre_id(&self, c: [usize; 3], n: usize) -> u64 {
        let g = self.global;
        let edges = (g[0] * g[1] * g[2] * 3) as u64;
        let p = [0, 1, 2].map(|a| (c[a] + self.offset[a]) as u64);
        let cell = (p[2] * g[1] as u64 + p[1]) * g[0] as u64 + p[0];
        edges + cell * 16 + n as u64
    }

    /// The global id of the edge from local grid point `p` along `axis`.
    fn edge_id(&self, p: [usize; 3], axis: usize) -> u64 {
        let g = self.global;
        let q = [0, 1, 2].map(|a| (p[a] + self.offset[a]) as u64);
        ((q[2] * g[1] as u64 + q[1]) * g[0] as u64 + q[0]) * 3 + axis as u64
    }

    /// The layers of cells `[k_start, k_end)` of slab `s`.
    fn layers(&self, s: usize) -> (usize, usize) {
        let k_start = self.cells.0[2] + s * SLAB;
        (k_start, (k_start + SLAB).min(self.cells.1[2]))
    }

    /// Words of 64 voxels per grid row.
    fn words(&self) -> usize {
        self.dims[0].div_ceil(64)
    }

    /// The above-level masks of every row of grid planes `k_start..=k_end`.
    fn plane_masks(&self, k_start: usize, k_end: usize) -> Mask {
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
    fn keep(&self) -> (Mask, Mask) {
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
    fn edge_rows(&self, masks: &[u64], k_start: usize, k_end: usize) -> EdgeRows {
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
    fn count_edges(&self, masks: &[u64], k_start: usize, k_end: usize) -> usize {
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
    fn owned_planes(&self, k_start: usize, k_end: usize) -> usize {
        k_end - k_start + (k_end == self.cells.1[2]) as usize
    }

    /// What slab `s` adds to the mesh, and each mixed cell's case for [`Self::fill`].
    fn count(&self, s: usize) -> SlabCount {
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
    unsafe fn count_popcnt(&self, s: usize) -> SlabCount {
        self.count_here::<false>(s)
    }

    /// [`Self::count`] with the cells' cases taken 64 at a time ([`cell_cases::cases64`]).
    ///
    /// # Safety
    /// The CPU must have POPCNT and what [`crate::mesh::avx512`] checks.
    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
    #[target_feature(enable = "popcnt,bmi2,avx512f,avx512bw,avx512vbmi,avx512vbmi2,gfni")]
    unsafe fn count_avx512(&self, s: usize) -> SlabCount {
        self.count_here::<true>(s)
    }

    #[inline(always)]
    fn count_here<const VECTOR: bool>(&self, s: usize) -> SlabCount {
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
                    // vector (a copy of each word's entries instead called `memmove` per word:
                    // 2 % of the time).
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
    fn decide(&self, ambiguous: u8, [i, j, k]: [usize; 3]) -> u8 {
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

    /// The vertex on the edge from `p` along `axis` into slot `o` of `out` (and its id,
    /// when ids are wanted).
    #[inline(always)]
    fn put_vertex(&self, p: [usize; 3], axis: usize, o: usize, out: &mut SlabOut<'_>) {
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
    fn put_surface(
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
    unsafe fn list_edges(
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

    /// The vertices of edges `o .. o + n` of `list` into the same slots of `out`; returns
    /// the slot after.
    ///
    /// # Safety
    /// The CPU must have AVX-512 F and DQ.
    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
    #[inline(always)]
    unsafe fn put_wide(
        &self,
        m: &EdgeMaths<'_, T>,
        list: &EdgeList,
        o: usize,
        n: usize,
        out: &mut SlabOut<'_>,
    ) -> usize {
        let slots = VertexSlots {
            positions: &mut out.vertices[o..o + n],
            normals: &mut out.normals[o..o + n],
        };
        // SAFETY: the caller has the CPU features; `maths` is only made where the kernel is
        // usable.
        if unsafe { m.vertices16(list, o, slots) } {
            if !out.ids.is_empty() {
                for i in o..o + n {
                    let (p, axis) = list.edge(i);
                    out.ids[i].write(self.edge_id(p, axis));
                }
            }
        } else {
            for i in o..o + n {
                let (p, axis) = list.edge(i);
                self.put_vertex(p, axis, i, out);
            }
        }
        o + n
    }

    /// The batch's vertices into slots `o..` of `out`, emptying it; returns the slot after.
    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
    #[inline(always)]
    fn put_batch(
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
    fn fill(&self, s: usize, count: &SlabCount, firsts: [u32; 2], out: SlabOut<'_>) {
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
    unsafe fn fill_popcnt(&self, s: usize, count: &SlabCount, firsts: [u32; 2], out: SlabOut<'_>) {
        self.fill_here::<false>(s, count, firsts, out)
    }

    /// [`Self::fill`] with the cells' vertex numbers and triangles taken by [`edge_ids`].
    ///
    /// # Safety
    /// The CPU must have POPCNT and what [`crate::mesh::avx512`] checks.
    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
    #[target_feature(enable = "popcnt,avx2,avx512f,avx512bw,avx512dq,avx512vbmi2,avx512vpopcntdq")]
    unsafe fn fill_avx512(&self, s: usize, count: &SlabCount, firsts: [u32; 2], out: SlabOut<'_>) {
        self.fill_here::<true>(s, count, firsts, out)
    }

    #[inline(always)]
    fn fill_here<const VECTOR: bool>(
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

        // With AVX-512: the edges listed first, then their vertices sixteen at a time.
        #[cfg(all(target_arch = "x86_64", feature = "simd"))]
        let listed = if let (true, Some(m)) = (VECTOR, &maths) {
            // SAFETY: only `fill_avx512` sets VECTOR, compiled for what `list_edges` needs.
            let list = unsafe { self.list_edges(&rows, owned, k_start, count.edges) };
            let n = list.len();
            while o < n {
                // SAFETY: as above (VECTOR: compiled for AVX-512 F and DQ).
                o = unsafe { self.put_wide(m, &list, o, (n - o).min(WIDE), &mut out) };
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

/// `data[at + stride] - data[at - stride]` per axis (both neighbours must exist).
#[inline(always)]
fn central_difference<T: Voxel>(data: &[T], at: usize, stride: [usize; 3]) -> Vec3 {
    let v = |i: usize| data[i].to_f32();
    Vec3::new(
        v(at + 1) - v(at - 1),
        v(at + stride[1]) - v(at - stride[1]),
        v(at + stride[2]) - v(at - stride[2]),
    )
}

/// What a slab adds to the mesh (vertices on grid edges, loop centres, triangles), per mixed
/// cell in order its entry in the surface table (from its case and decider verdicts), the
/// masks of its grid planes and the words of its mixed cells (kept for the second pass, so
/// that the data is read once: in all, a little over one bit per voxel).
struct SlabCount {
    edges: usize,
    centres: usize,
    triangles: usize,
    cases: Vec<u16>,
    masks: Mask,
    /// Per row of cells (layer by layer), its words of mixed cells in range.
    mixed: Mask,
}

/// A mixed cell for [`Ctx::put_surface`]: its place, its surface, and the numbers of its
/// twelve edges' vertices (the rest of the array for its centres).
struct Cell<'s> {
    at: [usize; 3],
    surface: &'s CellSurface,
    ids: [u32; CENTRE as usize + 4],
}

/// A slab's piece of the output.
struct SlabOut<'o> {
    vertices: &'o mut [MaybeUninit<[f64; 3]>],
    normals: &'o mut [MaybeUninit<[f32; 3]>],
    /// Empty unless the caller wants vertex ids.
    ids: &'o mut [MaybeUninit<u64>],
    triangles: &'o mut [MaybeUninit<[u32; 3]>],
}

/// A slab's crossed grid edges as bit rows: per grid plane `pk` (from the slab's first) and
/// row `j`, its x edges then its y edges; then per layer of cells, the z edges from each row
/// of its lower plane. A vertex's number is its row and word's first number plus the set bits
/// before it in the word, so cells find their vertices without a lookup table.
struct EdgeRows {
    words: usize,
    ny: usize,
    planes: usize,
    bits: Vec<u64>,
    /// Per row and word, the number of its first vertex (set by [`EdgeRows::number`]).
    first: Vec<u32>,
}

#[cfg(all(target_arch = "x86_64", feature = "simd"))]
thread_local! {
    /// This thread's edge list: a slab's is a few hundred KiB, zeroed once.
    static EDGE_LIST: std::cell::Cell<EdgeList> = const { std::cell::Cell::new(EdgeList::new()) };
}

thread_local! {
    /// The buffers of this thread's last [`EdgeRows`]: a slab's are a few hundred KiB, which
    /// fresh from the allocator would cost a page fault per 4 KiB on every slab.
    static EDGE_ROWS: std::cell::Cell<(Vec<u64>, Vec<u32>)> =
        const { std::cell::Cell::new((Vec::new(), Vec::new())) };
}

impl Drop for EdgeRows {
    fn drop(&mut self) {
        let buffers = (
            std::mem::take(&mut self.bits),
            std::mem::take(&mut self.first),
        );
        EDGE_ROWS.set(buffers);
    }
}

impl EdgeRows {
    fn xy(&self, pk: usize, j: usize, axis: usize) -> usize {
        (pk * self.ny + j) * 2 + axis
    }

    fn z(&self, lk: usize, j: usize) -> usize {
        self.planes * self.ny * 2 + lk * self.ny + j
    }

    /// Plane or layer, grid row and axis of row `r`.
    fn whose(&self, r: usize) -> (usize, usize, usize) {
        let xy = self.planes * self.ny * 2;
        if r < xy {
            (r / 2 / self.ny, r / 2 % self.ny, r % 2)
        } else {
            ((r - xy) / self.ny, (r - xy) % self.ny, 2)
        }
    }

    /// Number the edges in the order of [`Ctx::fill`]: the owned planes' x and y edges from
    /// `firsts[0]`, then the z edges; the last plane, when not owned, from `firsts[1]`.
    #[inline(always)]
    fn number(&mut self, owned: usize, firsts: [u32; 2]) {
        self.first.clear();
        self.first.resize(self.bits.len(), 0);
        let (xy_owned, z_rows) = (
            self.xy(owned, 0, 0),
            self.z(0, 0)..self.z(self.planes - 1, 0),
        );
        let xy_end = self.z(0, 0);
        let w = self.words;
        let (bits, first) = (&self.bits, &mut self.first);
        let mut run = |rows: std::ops::Range<usize>, mut id: u32| -> u32 {
            for (first, bits) in first[rows.start * w..rows.end * w]
                .iter_mut()
                .zip(&bits[rows.start * w..rows.end * w])
            {
                *first = id;
                id += bits.count_ones();
            }
            id
        };
        let id = run(0..xy_owned, firsts[0]);
        run(z_rows, id);
        if owned < self.planes {
            run(xy_owned..xy_end, firsts[1]);
        }
    }
}

#[cfg(all(test, target_arch = "x86_64", feature = "simd"))]
mod tests {
    use super::*;
    use crate::mesh::edge_vertices::LANES;

    /// The vector kernel gives every interior vertex to the bit of the one-vertex code, under
    /// a skewed geometry, for each integer voxel type.
    fn vector_vertices_equal_scalar<T: Voxel>(make: impl Fn(u64) -> T) {
        if !crate::cpu::test_can_run("avx2", crate::cpu::has_avx2()) {
            return;
        }
        let dims = [11usize, 9, 7];
        let data: Vec<T> = (0..dims.iter().product::<usize>() as u64)
            .map(make)
            .collect();
        let grid = Grid::new(&data, dims).unwrap();
        let (c, s) = (0.8f64, 0.6f64);
        let g = Geometry::new(
            [0.7, 1.3, 2.1],
            [-4.0, 2.5, 10.0],
            [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
        )
        .unwrap();
        let levels = [data[5].to_f32() + 0.25, data[40].to_f32() - 0.5];
        let mut compared = 0;
        for level in levels {
            let ctx = Ctx::new(
                &grid,
                &g,
                level,
                [3, 1, 2],
                [20, 20, 20],
                ([0; 3], dims),
                Kernels::Auto,
            );
            let m = ctx.edge_maths();
            for axis in 0..3 {
                for k in 1..dims[2] - 1 {
                    for j in 1..dims[1] - 1 {
                        let xs: Vec<usize> = (1..dims[0] - 1)
                            .filter(|&x| m.interior([x, j, k], axis))
                            .collect();
                        // Batches of every size from one to eight lanes, across rows and
                        // axes.
                        let n = 1 + (j + k + axis) % LANES;
                        for some in xs.chunks(n) {
                            let mut batch = Batch::new();
                            for (l, &x) in some.iter().enumerate() {
                                // Every other lane takes the next axis's edge at the point.
                                let a = if l % 2 == 1 && m.interior([x, j, k], (axis + 1) % 3) {
                                    (axis + 1) % 3
                                } else {
                                    axis
                                };
                                batch.push([x, j, k], a, x + (k * dims[1] + j) * dims[0]);
                            }
                            let edges: Vec<_> = batch.edges().collect();
                            let mut pos = vec![MaybeUninit::uninit(); some.len()];
                            let mut nrm = vec![MaybeUninit::uninit(); some.len()];
                            let slots = VertexSlots {
                                positions: &mut pos,
                                normals: &mut nrm,
                            };
                            assert!(m.usable());
                            // SAFETY: AVX2 was checked above, and the grid is usable.
                            assert!(unsafe { m.vertices8(&batch, slots) });
                            for (l, &(p, a)) in edges.iter().enumerate() {
                                // SAFETY: `vertices8` wrote every slot, as it returned true.
                                let got = unsafe { (pos[l].assume_init(), nrm[l].assume_init()) };
                                let want = ctx.vertex(p, a);
                                let bits = |v: ([f64; 3], [f32; 3])| {
                                    (v.0.map(f64::to_bits), v.1.map(f32::to_bits))
                                };
                                assert_eq!(bits(got), bits(want), "{p:?} {a}");
                                compared += 1;
                            }
                        }
                        // An edge that is not interior is refused, and nothing written.
                        let mut pos = vec![MaybeUninit::uninit(); 1];
                        let mut nrm = vec![MaybeUninit::uninit(); 1];
                        let slots = VertexSlots {
                            positions: &mut pos,
                            normals: &mut nrm,
                        };
                        let mut edge = Batch::new();
                        let x = dims[0] - 1;
                        edge.push([x, j, k], axis, x + (k * dims[1] + j) * dims[0]);
                        // SAFETY: as above.
                        assert!(!unsafe { m.vertices8(&edge, slots) });
                    }
                }
            }
        }
        assert!(compared > 500, "{compared}");
    }

    /// The sixteen-lane kernel, on lists of every length from one to sixteen edges across
    /// rows and axes, gives every interior vertex to the bit of the one-vertex code, and
    /// refuses a list with an edge that is not interior.
    fn wide_vertices_equal_scalar<T: Voxel>(make: impl Fn(u64) -> T) {
        if !crate::cpu::test_can_run("avx512", crate::cpu::has_avx512()) {
            return;
        }
        let dims = [13usize, 9, 8];
        let data: Vec<T> = (0..dims.iter().product::<usize>() as u64)
            .map(make)
            .collect();
        let grid = Grid::new(&data, dims).unwrap();
        let (c, s) = (0.6f64, 0.8f64);
        let g = Geometry::new(
            [1.1, 0.4, 2.7],
            [3.0, -7.5, 1.0],
            [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
        )
        .unwrap();
        let at = |[x, j, k]: [usize; 3]| x + (k * dims[1] + j) * dims[0];
        let mut compared = 0;
        for level in [data[7].to_f32() + 0.25, data[50].to_f32() - 0.5] {
            let ctx = Ctx::new(
                &grid,
                &g,
                level,
                [2, 0, 5],
                [30, 30, 30],
                ([0; 3], dims),
                Kernels::Auto,
            );
            let m = ctx.edge_maths();
            // Every interior edge, axis after axis, row after row.
            let mut edges = Vec::new();
            for axis in 0..3 {
                for k in 1..dims[2] - 1 {
                    for j in 1..dims[1] - 1 {
                        for x in 1..dims[0] - 1 {
                            if m.interior([x, j, k], axis) {
                                edges.push(([x, j, k], axis));
                            }
                        }
                    }
                }
            }
            let mut start = 0;
            for n in (1..=WIDE).cycle() {
                if start + n > edges.len() {
                    break;
                }
                let some = &edges[start..start + n];
                start += n;
                // Listed after a few edges of another list, as in a slab's list.
                let mut list = EdgeList::new();
                list.reset(64);
                for &(p, axis) in edges[..3].iter().chain(some) {
                    list.push(p, axis, at(p));
                }
                let mut pos = vec![MaybeUninit::uninit(); n];
                let mut nrm = vec![MaybeUninit::uninit(); n];
                let slots = VertexSlots {
                    positions: &mut pos,
                    normals: &mut nrm,
                };
                assert!(m.usable());
                // SAFETY: the CPU features were checked above, and the grid is usable.
                assert!(
                    unsafe { m.vertices16(&list, 3, slots) },
                    "{n} edges from {start}"
                );
                for (l, &(p, axis)) in some.iter().enumerate() {
                    // SAFETY: `vertices16` wrote every slot, as it returned true.
                    let got = unsafe { (pos[l].assume_init(), nrm[l].assume_init()) };
                    let bits =
                        |v: ([f64; 3], [f32; 3])| (v.0.map(f64::to_bits), v.1.map(f32::to_bits));
                    assert_eq!(bits(got), bits(ctx.vertex(p, axis)), "{p:?} {axis}");
                    compared += 1;
                }
            }
            // An edge on the grid's side among interior ones is refused, nothing written.
            let sides = [
                ([0, 3, 3], 1),
                ([dims[0] - 2, 3, 3], 0),
                ([4, dims[1] - 2, 3], 1),
                ([4, 3, dims[2] - 2], 2),
            ];
            for (side, axis) in sides {
                let mut list = EdgeList::new();
                list.reset(16);
                for &(p, axis) in &edges[..5] {
                    list.push(p, axis, at(p));
                }
                list.push(side, axis, at(side));
                let mut pos = vec![MaybeUninit::uninit(); 6];
                let mut nrm = vec![MaybeUninit::uninit(); 6];
                let slots = VertexSlots {
                    positions: &mut pos,
                    normals: &mut nrm,
                };
                assert!(!m.interior(side, axis));
                // SAFETY: as above.
                assert!(!unsafe { m.vertices16(&list, 0, slots) }, "{side:?} {axis}");
            }
        }
        assert!(compared > 1000, "{compared}");
    }

    #[test]
    fn wide_vertices_equal_scalar_for_integer_voxels() {
        wide_vertices_equal_scalar(|i| ((i * 37 + 11) % 251) as u8);
        wide_vertices_equal_scalar(|i| ((i * 7919 + 3) % 65521) as u16);
        wide_vertices_equal_scalar(|i| (((i * 7919 + 3) % 65521) as u16 as i16).wrapping_sub(3));
    }

    /// The mesh of `data` with and without the AVX-512 kernels, the same to the bit.
    fn wide_equals_narrow<T: Voxel>(data: &[T], dims: [usize; 3], level: f32) -> usize {
        let grid = Grid::new(data, dims).unwrap();
        let g = Geometry::new(
            [0.7, 1.3, 2.1],
            [-4.0, 2.5, 10.0],
            Geometry::default().direction,
        )
        .unwrap();
        let cells = ([0; 3], [dims[0] - 1, dims[1] - 1, dims[2] - 1]);
        let ctx = |kernels| Ctx::new(&grid, &g, level, [0; 3], dims, cells, kernels);
        let (a, ids_a) = ctx(Kernels::Auto).run(&Exec::threads(2)).unwrap();
        for kernels in [Kernels::Avx2, Kernels::Portable] {
            let (b, ids_b) = ctx(kernels).run(&Exec::threads(2)).unwrap();
            assert_eq!(a, b, "level {level}, {kernels:?}");
            assert_eq!(ids_a, ids_b);
        }
        a.triangles.len()
    }

    #[test]
    fn every_kernel_level_gives_the_same_mesh() {
        // Where the CPU lacks AVX-512 (or AVX2), the levels it lacks fall back to the ones it
        // has: the comparison still covers the rest.
        crate::cpu::test_can_run("avx512", crate::cpu::has_avx512());
        // Noise (every case, many ambiguous faces, cells at x = 63 and 64 of a word) and a
        // smooth ball, in rows of 130 voxels (three words, the last partial).
        let dims = [130usize, 7, 19];
        let n = dims.iter().product::<usize>();
        let mut seed = 5u64;
        let noise: Vec<u8> = (0..n)
            .map(|_| {
                seed ^= seed << 13;
                seed ^= seed >> 7;
                seed ^= seed << 17;
                (seed % 256) as u8
            })
            .collect();
        let ball: Vec<u16> = (0..n)
            .map(|i| {
                let (x, y, z) = (i % dims[0], i / dims[0] % dims[1], i / dims[0] / dims[1]);
                let d2 = (x as f64 - 64.0).powi(2)
                    + (3.0 * (y as f64 - 3.0)).powi(2)
                    + (z as f64 - 9.0).powi(2);
                (1000.0 - 60.0 * d2.sqrt()).max(0.0) as u16
            })
            .collect();
        let mut triangles = 0;
        for level in [40.5, 127.5, 200.0] {
            triangles += wide_equals_narrow(&noise, dims, level);
        }
        triangles += wide_equals_narrow(&ball, dims, 500.0);
        let floats: Vec<f32> = noise.iter().map(|&v| v as f32 * 0.5 - 3.0).collect();
        triangles += wide_equals_narrow(&floats, dims, 10.25);
        assert!(triangles > 50_000, "{triangles}");
    }

    #[test]
    fn vector_vertices_equal_scalar_for_integer_voxels() {
        vector_vertices_equal_scalar(|i| ((i * 37 + 11) % 251) as u8);
        vector_vertices_equal_scalar(|i| ((i * 7919 + 3) % 65521) as u16);
        vector_vertices_equal_scalar(|i| (((i * 7919 + 3) % 65521) as u16 as i16).wrapping_sub(3));
    }
}
