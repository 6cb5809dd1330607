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
//! (`edge_ids.rs`), and the slab's crossed edges are listed first (`edge_list.rs`), then their vertices made
//! eight at a time by the same kernel as without it; the mesh is the same to the bit either way.
//!
//! The cell tables are in `cell_surface.rs`.

#[cfg(all(target_arch = "x86_64", feature = "simd"))]
use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
use std::mem::MaybeUninit;

use glam::{DMat3, DVec3, Mat3, Vec3};
use rayon::prelude::*;

use crate::error::{ensure_param, try_reserve, Result};
use crate::exec::{Exec, Kernels};
use crate::mesh::cell_surface::{
    all_surfaces, cell_counts_table, quick_surfaces, surface_index, CellSurface, AMBIGUOUS, CENTRE,
    CORNER, EDGES, EDGE_DX, FACES,
};
#[cfg(all(target_arch = "x86_64", feature = "simd"))]
use crate::mesh::edge_list::EdgeList;
#[cfg(all(target_arch = "x86_64", feature = "simd"))]
use crate::mesh::edge_vertices::{Batch, EdgeMaths, VertexSlots, LANES};
use crate::mesh::{cell_cases, edge_ids, row_mask, Mesh, NAN_END};
use crate::volume::{Geometry, Grid, Voxel};

/// Options of [`isosurface`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IsoSettings {
    /// The level; corners with values above it are inside.
    pub level: f32,
    /// Kernels and threads (the mesh is the same to the bit whatever they are).
    pub exec: Exec,
    /// Most triangles the mesh may have (counted before any is written); more is an
    /// [`Error::Limit`](crate::Error::Limit).
    pub max_triangles: usize,
}

/// The default of [`IsoSettings::max_triangles`]: about 5 GiB of vertices and triangles.
pub const DEFAULT_MAX_TRIANGLES: usize = 1 << 28;

impl Default for IsoSettings {
    fn default() -> Self {
        IsoSettings {
            level: 0.0,
            exec: Exec::default(),
            max_triangles: DEFAULT_MAX_TRIANGLES,
        }
    }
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
        max_triangles: settings.max_triangles,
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
    let ctx = Ctx {
        max_triangles: settings.max_triangles,
        ..Ctx::new(
            grid,
            geometry,
            settings.level,
            offset,
            global_dims,
            (c_lo, c_hi),
            settings.exec.kernels,
        )
    };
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
    /// Most triangles the mesh may have.
    max_triangles: usize,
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
        Ctx {
            grid,
            level,
            dims: grid.dims(),
            offset,
            global,
            cells,
            to_world: g.index_to_world_linear(),
            origin: DVec3::from_array(g.origin),
            grad_to_world: g.gradient_to_world().as_mat3(),
            want_ids: true,
            kernels,
            wide: kernels.avx512(),
            max_triangles: DEFAULT_MAX_TRIANGLES,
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
        if n_tri > self.max_triangles {
            return Err(crate::error::Error::Limit(format!(
                "the mesh would have {n_tri} triangles, above the limit of {}: raise \
                 max_triangles (--max-triangles), or mesh a smaller region or a smoother level",
                self.max_triangles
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
        let mut vertices: Vec<[f64; 3]> = Vec::new();
        let mut normals: Vec<[f32; 3]> = Vec::new();
        let mut ids: Vec<u64> = Vec::new();
        let mut triangles: Vec<[u32; 3]> = Vec::new();
        try_reserve(&mut vertices, total, "the mesh's vertices")?;
        try_reserve(&mut normals, total, "the mesh's normals")?;
        try_reserve(
            &mut ids,
            if self.want_ids { total } else { 0 },
            "the mesh's ids",
        )?;
        try_reserve(&mut triangles, n_tri, "the mesh's triangles")?;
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
        // An edge to a missing (NaN) voxel: see `NAN_END`.
        let missing = t.is_nan();
        let t = if missing { NAN_END } else { t };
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
        let g = if missing {
            // The unit step from the missing end towards the other, as a gradient: the values
            // rise away from what counts as below the level.
            let mut g = [0.0; 3];
            g[axis] = if a.is_nan() { 0.5 } else { -0.5 };
            Vec3::from_array(g)
        } else if interior {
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
    /// were read for the rows before), a couple of rows before they are needed, so that those
    /// gathers do not wait on memory.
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

mod count;
mod fill;
#[cfg(all(test, target_arch = "x86_64", feature = "simd"))]
mod tests;
