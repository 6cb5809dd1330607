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
//! Parallel over slabs of cells along z (rayon's dynamic scheduling); vertices are numbered by
//! slab, then by their first use within the slab, so the mesh does not depend on the thread
//! count. Within a slab an edge finds its vertex in a flat per-thread array; vertices on the
//! planes between slabs are matched through one flat array per plane when the slabs are joined.

use glam::{DMat3, DVec3};
use rayon::prelude::*;

use crate::error::{ensure_param, Result};
use crate::mesh::Mesh;
use crate::volume::{Geometry, Grid, Voxel};

/// Options of [`isosurface`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IsoSettings {
    /// The level; corners with values above it are inside.
    pub level: f32,
    /// Worker threads; `None` uses rayon's global pool.
    pub threads: Option<usize>,
}

/// Corners of a cell: bit 0 is +x, bit 1 is +y, bit 2 is +z.
const CORNER: [[usize; 3]; 8] = [
    [0, 0, 0],
    [1, 0, 0],
    [0, 1, 0],
    [1, 1, 0],
    [0, 0, 1],
    [1, 0, 1],
    [0, 1, 1],
    [1, 1, 1],
];

/// Each face's corners, counterclockwise as seen from outside the cell.
const FACES: [[usize; 4]; 6] = [
    [0, 4, 6, 2], // -x
    [1, 3, 7, 5], // +x
    [0, 1, 5, 4], // -y
    [2, 6, 7, 3], // +y
    [0, 2, 3, 1], // -z
    [4, 5, 7, 6], // +z
];

const SLAB: usize = 4;

/// Vertices or triangles per run of the final copy.
const COPY_CHUNK: usize = 16384;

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
    if let Some(t) = settings.threads {
        ensure_param!(
            (1..=1024).contains(&t),
            "threads",
            "must be between 1 and 1024, got {t}"
        );
    }
    let d = grid.dims();
    if d.iter().any(|&n| n < 2) {
        return Ok(Mesh::default());
    }
    let cells = ([0; 3], [d[0] - 1, d[1] - 1, d[2] - 1]);
    let ctx = Ctx {
        want_ids: false,
        ..Ctx::new(grid, geometry, settings.level, [0; 3], d, cells)
    };
    Ok(ctx.run(settings.threads)?.0)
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
    Ctx::new(grid, &Geometry::default(), level, [0; 3], d, cells).slab_times()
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
    );
    ctx.run(settings.threads)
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

/// One slab's mesh with vertices keyed by their global edge id.
#[derive(Default)]
struct Part {
    edges: Vec<u64>,
    /// Per vertex: where it lies on the slab's first or last grid plane (the only places the
    /// neighbouring slab may have it too), else [`NOT_SHARED`].
    shared: Vec<u32>,
    vertices: Vec<[f64; 3]>,
    normals: Vec<[f32; 3]>,
    triangles: Vec<[u32; 3]>,
}

/// Parts of earlier runs, emptied but with their memory: fresh memory costs a page fault per
/// 4 KiB on first touch, about a fifth of a run on engine. At most [`SPARE_BYTES`] are kept.
static SPARE_PARTS: std::sync::Mutex<Vec<Part>> = std::sync::Mutex::new(Vec::new());
const SPARE_BYTES: usize = 64 << 20;

impl Part {
    /// An empty part, with the memory of an earlier one when there is one.
    fn take() -> Part {
        let spare = SPARE_PARTS.lock().ok().and_then(|mut v| v.pop());
        let mut part = spare.unwrap_or_default();
        part.edges.clear();
        part.shared.clear();
        part.vertices.clear();
        part.normals.clear();
        part.triangles.clear();
        part
    }

    fn bytes(&self) -> usize {
        self.edges.capacity() * 8
            + self.shared.capacity() * 4
            + self.vertices.capacity() * 24
            + self.normals.capacity() * 12
            + self.triangles.capacity() * 12
    }

    /// Keep `parts` for later runs, up to [`SPARE_BYTES`] in all.
    fn give_back(parts: Vec<Part>) {
        let Ok(mut spare) = SPARE_PARTS.lock() else {
            return;
        };
        let mut held: usize = spare.iter().map(Part::bytes).sum();
        for part in parts {
            let b = part.bytes();
            if held + b <= SPARE_BYTES {
                held += b;
                spare.push(part);
            }
        }
    }
}

/// A vertex inside its slab.
const NOT_SHARED: u32 = u32::MAX;
/// Flag of a [`Part::shared`] entry on the slab's last plane (else its first); the rest is the
/// x or y edge's slot in the plane, `(y * nx + x) * 2 + axis`.
const LAST_PLANE: u32 = 1 << 31;

/// Join slab meshes, giving a vertex on a shared plane the number of its first appearance;
/// also the global id of every vertex when `want_ids` (else no ids).
///
/// Numbering is sequential and cheap (a vertex on a slab's first plane takes the number the
/// slab before gave it on its last plane, through one flat array per plane); the copying and
/// the renumbering of triangles then run in parallel, slab by slab.
fn weld(parts: Vec<Part>, plane: usize, want_ids: bool) -> (Mesh, Vec<u64>) {
    // Numbers: per part, its vertices' final numbers and where its new vertices start.
    let mut before = vec![u32::MAX; plane];
    let mut after = vec![u32::MAX; plane];
    let mut next = 0u32;
    let mut locals = Vec::with_capacity(parts.len());
    let mut firsts = Vec::with_capacity(parts.len());
    // Per part, per run of COPY_CHUNK of its vertices, how many are new (numbered here): the
    // copy below goes run by run, so that one dense slab does not leave a worker idle.
    let mut fresh = Vec::with_capacity(parts.len());
    for (s, part) in parts.iter().enumerate() {
        firsts.push(next);
        let mut local = Vec::with_capacity(part.shared.len());
        let mut new_in = vec![0usize; part.shared.len().div_ceil(COPY_CHUNK)];
        for (k, &sh) in part.shared.iter().enumerate() {
            let seen = sh != NOT_SHARED && sh & LAST_PLANE == 0 && before[sh as usize] != u32::MAX;
            let id = if seen {
                before[sh as usize]
            } else {
                new_in[k / COPY_CHUNK] += 1;
                next += 1;
                next - 1
            };
            if sh != NOT_SHARED && sh & LAST_PLANE != 0 {
                after[(sh & !LAST_PLANE) as usize] = id;
            }
            local.push(id);
        }
        // `before` held the last plane of the slab before; the next slab's first plane is
        // this one's last.
        if s > 0 {
            for &sh in &parts[s - 1].shared {
                if sh != NOT_SHARED && sh & LAST_PLANE != 0 {
                    before[(sh & !LAST_PLANE) as usize] = u32::MAX;
                }
            }
        }
        std::mem::swap(&mut before, &mut after);
        locals.push(local);
        fresh.push(new_in);
    }
    let total = next as usize;
    let n_tri: usize = parts.iter().map(|p| p.triangles.len()).sum();
    // Each part's new vertices and its triangles are contiguous in the output. The output is
    // written once, in parallel, into uninitialised memory: zeroing it first would be a serial
    // pass as long as the copy (the allocator reuses freed memory, which must then be cleared).
    let counts: Vec<usize> = firsts
        .iter()
        .enumerate()
        .map(|(s, &f)| firsts.get(s + 1).map_or(next, |&n| n) as usize - f as usize)
        .collect();
    let tri_counts: Vec<usize> = parts.iter().map(|p| p.triangles.len()).collect();
    let mut vertices: Vec<[f64; 3]> = Vec::with_capacity(total);
    let mut normals: Vec<[f32; 3]> = Vec::with_capacity(total);
    let mut ids: Vec<u64> = Vec::with_capacity(if want_ids { total } else { 0 });
    let mut triangles: Vec<[u32; 3]> = Vec::with_capacity(n_tri);
    let vs = split_by(&mut vertices.spare_capacity_mut()[..total], &counts);
    let ns = split_by(&mut normals.spare_capacity_mut()[..total], &counts);
    let id_counts: Vec<usize> = if want_ids {
        counts.clone()
    } else {
        vec![0; counts.len()]
    };
    let is = split_by(&mut ids.spare_capacity_mut()[..], &id_counts);
    let ts = split_by(&mut triangles.spare_capacity_mut()[..n_tri], &tri_counts);
    // The copy as runs of at most COPY_CHUNK vertices or triangles of one part, each with the
    // pieces of the output it fills: a part's new vertices were numbered in order, so a run's
    // new vertices fill a contiguous piece, as long as its count of them.
    let mut runs = Vec::new();
    for (s, ((v, n), i)) in vs.into_iter().zip(ns).zip(is).enumerate() {
        let lens = &fresh[s];
        let no_ids = vec![0; lens.len()];
        let pieces = split_by(v, lens)
            .into_iter()
            .zip(split_by(n, lens))
            .zip(split_by(i, if want_ids { lens } else { &no_ids }));
        let mut base = 0;
        for (c, ((v, n), i)) in pieces.enumerate() {
            let ks = c * COPY_CHUNK..((c + 1) * COPY_CHUNK).min(locals[s].len());
            let len = v.len();
            runs.push((s, ks, base, v, n, i));
            base += len;
        }
    }
    let written: usize = runs
        .into_par_iter()
        .map(|(s, ks, base, v, n, i)| {
            let (part, local, first) = (&parts[s], &locals[s], firsts[s]);
            let mut o = 0;
            for k in ks {
                if local[k] >= first {
                    assert_eq!(
                        (local[k] - first) as usize,
                        base + o,
                        "new vertices in order"
                    );
                    v[o].write(part.vertices[k]);
                    n[o].write(part.normals[k]);
                    if let Some(slot) = i.get_mut(o) {
                        slot.write(part.edges[k]);
                    }
                    o += 1;
                }
            }
            assert_eq!(o, v.len(), "every new vertex of a run is written once");
            assert!(i.is_empty() || i.len() == o, "ids for all or none");
            o
        })
        .sum();
    assert_eq!(written, total);
    let tri_runs: Vec<_> = ts
        .into_iter()
        .enumerate()
        .flat_map(|(s, t)| {
            let src = parts[s].triangles.chunks(COPY_CHUNK);
            t.chunks_mut(COPY_CHUNK)
                .zip(src)
                .map(move |(t, src)| (s, t, src))
        })
        .collect();
    tri_runs.into_par_iter().for_each(|(s, t, src)| {
        assert_eq!(t.len(), src.len(), "a triangle run fills its piece");
        for (out, tri) in t.iter_mut().zip(src) {
            out.write(tri.map(|x| locals[s][x as usize]));
        }
    });
    // SAFETY: the numbering gives part s's new vertices the numbers first_s .. first_s +
    // count_s, one each, so slot o = id - first_s of its piece is written exactly once for
    // each o < count_s: each run writes its piece's slots 0, 1, ... in turn, and the assertions
    // above checked that every run filled its piece (the runs' pieces tile the part's); every
    // triangle slot is written by the zip over a run of the part's triangles (the pieces have
    // their lengths, asserted). So all `total` vertices and normals, the ids when wanted (each piece then as
    // long as the vertices', asserted above), and all `n_tri` triangles are initialised. Exercised by every marching-cubes test.
    unsafe {
        vertices.set_len(total);
        normals.set_len(total);
        ids.set_len(if want_ids { total } else { 0 });
        triangles.set_len(n_tri);
    }
    Part::give_back(parts);
    let mesh = Mesh {
        vertices,
        normals,
        triangles,
    };
    (mesh, ids)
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

/// Per thread, the vertex of each edge from the grid points of two planes (`u32::MAX`: none
/// yet): a layer of cells reads the plane below and above it, and a plane is reset, by the
/// list of edges set in it, once the layer above it is done. Kept per thread and reused, so
/// the memory (two planes of edges) is touched once, not once per slab.
struct EdgeMap {
    index: Vec<u32>,
    set: [Vec<usize>; 2],
}

impl EdgeMap {
    /// Run `f` with this thread's map, sized for planes of `plane` grid points.
    fn with<R>(plane: usize, f: impl FnOnce(&mut EdgeMap) -> R) -> R {
        thread_local! {
            static MAP: std::cell::RefCell<EdgeMap> = const {
                std::cell::RefCell::new(EdgeMap { index: Vec::new(), set: [Vec::new(), Vec::new()] })
            };
        }
        MAP.with(|m| {
            let mut m = m.borrow_mut();
            if m.index.len() < 2 * plane * 3 {
                m.index = vec![u32::MAX; 2 * plane * 3];
            }
            m.clear(0);
            m.clear(1);
            f(&mut m)
        })
    }

    /// Forget the vertices of plane parity `z`.
    fn clear(&mut self, z: usize) {
        for &k in &self.set[z] {
            self.index[k] = u32::MAX;
        }
        self.set[z].clear();
    }
}

/// One loop of a cell's surface: its crossing edges in order, each as (lower corner, axis),
/// and how it is triangulated: a fan from loop vertex `apex`, or (`None`) around a centre
/// vertex of its own, numbered `id` among the cell's loops.
#[derive(Debug, Clone, Copy)]
struct CellLoop {
    edges: [(u8, u8); 12],
    n: u8,
    apex: Option<u8>,
    id: u8,
}

/// Per case, the faces with four crossings, where the asymptotic decider chooses.
const AMBIGUOUS: [u8; 256] = {
    let mut out = [0u8; 256];
    let mut case = 0;
    while case < 256 {
        let mut f = 0;
        while f < 6 {
            let mut changes = 0;
            let mut e = 0;
            while e < 4 {
                let a = (case >> FACES[f][e]) & 1;
                let b = (case >> FACES[f][(e + 1) % 4]) & 1;
                changes += (a != b) as u32;
                e += 1;
            }
            if changes == 4 {
                out[case] |= 1 << f;
            }
            f += 1;
        }
        case += 1;
    }
    out
};

/// The loops of a cell of corner signs `case` whose ambiguous faces join their above-level
/// corners where `joined` has the face's bit, from a table built on first use.
fn cell_loops(case: u8, joined: u8) -> &'static [CellLoop] {
    static TABLE: std::sync::OnceLock<Vec<Vec<CellLoop>>> = std::sync::OnceLock::new();
    let table = TABLE.get_or_init(|| {
        let mut t = vec![Vec::new(); 256 * 64];
        for case in 0..256usize {
            let amb = AMBIGUOUS[case];
            // Every subset of the ambiguous faces.
            let mut sub = amb;
            loop {
                t[case * 64 + sub as usize] = assemble(case as u8, sub);
                if sub == 0 {
                    break;
                }
                sub = (sub - 1) & amb;
            }
        }
        t
    });
    &table[case as usize * 64 + (joined & AMBIGUOUS[case as usize]) as usize]
}

/// The surface of one cell, assembled from its faces (see the module comment): on each face
/// the crossings are joined by directed segments (by `joined` where a face has four), the
/// segments chain into loops, and each loop gets a fan apex whose chords avoid the cell's
/// faces, or a centre vertex.
fn assemble(case: u8, joined: u8) -> Vec<CellLoop> {
    const NONE: (u8, u8) = (u8::MAX, u8::MAX);
    let key = |a: usize, b: usize| a.min(b) * 8 + a.max(b);
    let mut next = [NONE; 64];
    let mut starts: Vec<(usize, usize)> = Vec::new();
    for (f, face) in FACES.iter().enumerate() {
        let above = face.map(|c| case & (1 << c) != 0);
        // Crossings in counterclockwise order: (edge, entering the above side).
        let mut cross: [(usize, usize, bool); 4] = [(0, 0, false); 4];
        let mut n = 0;
        for e in 0..4 {
            let (a, b) = (face[e], face[(e + 1) % 4]);
            if above[e] != above[(e + 1) % 4] {
                cross[n] = (a, b, above[(e + 1) % 4]);
                n += 1;
            }
        }
        let mut link = |from: (usize, usize), to: (usize, usize)| {
            next[key(from.0, from.1)] = (to.0 as u8, to.1 as u8);
            starts.push(from);
        };
        match n {
            2 => {
                let (inn, out) = if cross[0].2 { (0, 1) } else { (1, 0) };
                link((cross[out].0, cross[out].1), (cross[inn].0, cross[inn].1));
            }
            4 => {
                // Each Out pairs with the In before it (separate) or after it (joined).
                let first_in = if cross[0].2 { 0 } else { 1 };
                for m in 0..2 {
                    let inn = (first_in + 2 * m) % 4;
                    let out = (inn + 1) % 4;
                    let target = if joined & (1 << f) != 0 {
                        (inn + 2) % 4
                    } else {
                        inn
                    };
                    link(
                        (cross[out].0, cross[out].1),
                        (cross[target].0, cross[target].1),
                    );
                }
            }
            _ => {}
        }
    }
    let mut loops = Vec::new();
    let mut used = [false; 64];
    for (loop_no, &start) in starts.iter().enumerate() {
        if used[key(start.0, start.1)] {
            continue;
        }
        let mut lp = CellLoop {
            edges: [(0, 0); 12],
            n: 0,
            apex: None,
            id: loop_no as u8,
        };
        let mut face_masks = [0u8; 12];
        let mut e = start;
        while !used[key(e.0, e.1)] {
            used[key(e.0, e.1)] = true;
            let (lo, hi) = (e.0.min(e.1), e.0.max(e.1));
            let axis = (hi ^ lo).trailing_zeros() as usize;
            // The two cell faces this edge lies on (face 2b + side of axis b).
            let mut mask = 0u8;
            for b in (0..3).filter(|&b| b != axis) {
                mask |= 1 << (2 * b + (lo >> b & 1));
            }
            face_masks[lp.n as usize] = mask;
            lp.edges[lp.n as usize] = (lo as u8, axis as u8);
            lp.n += 1;
            match next[key(e.0, e.1)] {
                NONE => break,
                (a, b) => e = (a as usize, b as usize),
            }
        }
        let n = lp.n as usize;
        // A fan from one loop vertex draws chords from it; a chord between two vertices on
        // one face could be drawn by the neighbouring cell too. Fan from the first vertex
        // whose chords all avoid that, else give the loop a centre vertex of its own.
        lp.apex = (0..n)
            .find(|&a| (2..n - 1).all(|o| face_masks[a] & face_masks[(a + o) % n] == 0))
            .map(|a| a as u8);
        loops.push(lp);
    }
    loops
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
    /// Gradient in index units to world units: direction * diag(1 / spacing).
    grad_to_world: DMat3,
    /// Whether the caller wants each vertex's global id (bricks weld by them).
    want_ids: bool,
}

impl<'g, 'a, T: Voxel> Ctx<'g, 'a, T> {
    fn new(
        grid: &'g Grid<'a, T>,
        g: &Geometry,
        level: f32,
        offset: [usize; 3],
        global: [usize; 3],
        cells: ([usize; 3], [usize; 3]),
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
            grad_to_world: dir * inv_s,
            want_ids: true,
        }
    }

    /// Mesh the cells in slabs along z, in parallel; weld the slabs.
    fn run(&self, threads: Option<usize>) -> Result<(Mesh, Vec<u64>)> {
        let slabs = (self.cells.1[2] - self.cells.0[2]).div_ceil(SLAB);
        let plane = self.dims[1] * self.dims[0];
        let run = || -> Vec<Part> {
            // One task per slab: rayon otherwise hands each worker a contiguous half and
            // splits further only when a worker runs dry, which leaves a dense block of slabs
            // (bonsai's lowest eighth holds most of its surface) to one worker.
            (0..slabs)
                .into_par_iter()
                .with_max_len(1)
                .map(|s| EdgeMap::with(plane, |map| self.slab(s, map)))
                .collect()
        };
        let plane = self.dims[0] * self.dims[1] * 2;
        crate::threads::with_threads(threads, || weld(run(), plane, self.want_ids))
    }

    /// Seconds each slab takes on its own, in order (for the load-balance report).
    fn slab_times(&self) -> Vec<f64> {
        let slabs = (self.cells.1[2] - self.cells.0[2]).div_ceil(SLAB);
        let plane = self.dims[1] * self.dims[0];
        (0..slabs)
            .map(|s| {
                let t = std::time::Instant::now();
                std::hint::black_box(EdgeMap::with(plane, |map| self.slab(s, map)));
                t.elapsed().as_secs_f64()
            })
            .collect()
    }

    #[inline]
    fn value(&self, p: [usize; 3]) -> f32 {
        self.grid.get(p[0], p[1], p[2]).to_f32()
    }

    /// Central-difference gradient at a grid point, one-sided at the border.
    #[inline]
    fn gradient(&self, p: [usize; 3]) -> DVec3 {
        let data = self.grid.data();
        let stride = [1, self.dims[0], self.dims[0] * self.dims[1]];
        let at = p[0] + p[1] * stride[1] + p[2] * stride[2];
        let inside = (0..3).all(|a| p[a] > 0 && p[a] + 1 < self.dims[a]);
        let mut g = [0.0f64; 3];
        if inside {
            // Both neighbours on every axis: (hi - lo) / 2, as below with a span of 2.
            for a in 0..3 {
                let (lo, hi) = (data[at - stride[a]], data[at + stride[a]]);
                g[a] = (hi.to_f32() as f64 - lo.to_f32() as f64) / 2.0;
            }
            return self.grad_to_world * DVec3::from_array(g);
        }
        for a in 0..3 {
            let lo = if p[a] > 0 { at - stride[a] } else { at };
            let hi = if p[a] + 1 < self.dims[a] {
                at + stride[a]
            } else {
                at
            };
            let span = (p[a] + 1).min(self.dims[a] - 1) - p[a].saturating_sub(1);
            if span > 0 {
                g[a] = (data[hi].to_f32() as f64 - data[lo].to_f32() as f64) / span as f64;
            }
        }
        self.grad_to_world * DVec3::from_array(g)
    }

    /// The vertex where the level crosses the edge from grid point `p` along `axis`.
    fn vertex(&self, p: [usize; 3], axis: usize) -> ([f64; 3], [f32; 3]) {
        let mut q = p;
        q[axis] += 1;
        let (a, b) = (self.value(p) as f64, self.value(q) as f64);
        let t = ((self.level as f64 - a) / (b - a)).clamp(0.0, 1.0);
        let o = self.offset;
        let mut idx = DVec3::new(
            (p[0] + o[0]) as f64,
            (p[1] + o[1]) as f64,
            (p[2] + o[2]) as f64,
        );
        idx[axis] += t;
        let pos = self.origin + self.to_world * idx;
        let g = self.gradient(p) * (1.0 - t) + self.gradient(q) * t;
        let n = if g.length() > 0.0 {
            (-g).normalize()
        } else {
            DVec3::ZERO
        };
        (pos.to_array(), n.as_vec3().to_array())
    }

    /// The above-level mask of grid row `(j, k)` into `out` (`nx.div_ceil(64)` words), with
    /// `flags` as scratch.
    fn row_mask(&self, j: usize, k: usize, flags: &mut Vec<u8>, out: &mut [u64]) {
        let [nx, ny, _] = self.dims;
        let row = &self.grid.data()[(k * ny + j) * nx..][..nx];
        let level = self.level;
        // A 0/1 byte per voxel (this loop vectorizes), padded to whole words of eight...
        flags.clear();
        T::flag_above(row, level, flags);
        flags.resize(nx.next_multiple_of(64), 0);
        // ... then eight bytes become eight bits by one multiplication.
        for (word, bytes) in out.iter_mut().zip(flags.chunks_exact(64)) {
            let mut bits = 0u64;
            for (b, eight) in bytes.chunks_exact(8).enumerate() {
                let e = u64::from_le_bytes(eight.try_into().unwrap_or([0; 8]));
                bits |= (e.wrapping_mul(0x0102_0408_1020_4080) >> 56) << (8 * b);
            }
            *word = bits;
        }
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

    fn slab(&self, s: usize, map: &mut EdgeMap) -> Part {
        let [nx, ny, _] = self.dims;
        let (c0, c1) = self.cells;
        let mut part = Part::take();
        let data = self.grid.data();
        let mut loop_buf: Vec<u32> = Vec::with_capacity(12);
        let k_start = c0[2] + s * SLAB;
        let k_end = (k_start + SLAB).min(c1[2]);
        // Per grid row of this slab, which voxels lie above the level; per row of cells,
        // which cells have corners on both sides (the only ones that hold surface).
        let words = nx.div_ceil(64);
        let mut masks: Mask = vec![0; (k_end + 1 - k_start) * ny * words];
        let mut flags = Vec::with_capacity(nx.next_multiple_of(64));
        for (r, out) in masks.chunks_mut(words).enumerate() {
            self.row_mask(r % ny, k_start + r / ny, &mut flags, out);
        }
        let mask = |j: usize, k: usize| &masks[((k - k_start) * ny + j) * words..][..words];
        let cell_rows = (k_end - k_start) * (c1[1] - c0[1]);
        let mut mixed: Mask = vec![0; cell_rows * words];
        // Cells x in [c0[0], c1[0]) only.
        let keep: Mask = (0..words)
            .map(|w| {
                let bit = |x: usize| -> u64 {
                    let (lo, hi) = (64 * w, 64 * w + 64);
                    if x <= lo {
                        0
                    } else if x >= hi {
                        !0
                    } else {
                        (1u64 << (x - lo)) - 1
                    }
                };
                bit(c1[0]) & !bit(c0[0])
            })
            .collect();
        let mut count = 0usize;
        for (n, out) in mixed.chunks_mut(words).enumerate() {
            let (k, j) = (k_start + n / (c1[1] - c0[1]), c0[1] + n % (c1[1] - c0[1]));
            mixed_cells(
                [
                    mask(j, k),
                    mask(j + 1, k),
                    mask(j, k + 1),
                    mask(j + 1, k + 1),
                ],
                words,
                out,
            );
            for (o, &kp) in out.iter_mut().zip(&keep) {
                *o &= kp;
                count += o.count_ones() as usize;
            }
        }
        // About one new vertex and two triangles per mixed cell: reserve so that the part's
        // vectors rarely grow.
        let guess = count + 64;
        part.shared.reserve(guess);
        part.vertices.reserve(guess);
        part.normals.reserve(guess);
        part.triangles.reserve(2 * guess);
        if self.want_ids {
            part.edges.reserve(guess);
        }
        for k in k_start..k_end {
            for j in c0[1]..c1[1] {
                let n = (k - k_start) * (c1[1] - c0[1]) + (j - c0[1]);
                let cells = &mixed[n * words..][..words];
                let quad = [
                    mask(j, k),
                    mask(j + 1, k),
                    mask(j, k + 1),
                    mask(j + 1, k + 1),
                ];
                // The four rows of voxels around this row of cells (bit 1: +y, bit 2: +z).
                let rows4 = [(j, k), (j + 1, k), (j, k + 1), (j + 1, k + 1)]
                    .map(|(y, z)| &data[(z * ny + y) * nx..][..nx]);
                for (w, &word) in cells.iter().enumerate() {
                    let mut bits = word;
                    while bits != 0 {
                        let i = 64 * w + bits.trailing_zeros() as usize;
                        bits &= bits - 1;
                        let side = |r: usize, x: usize| (quad[r][x / 64] >> (x % 64)) & 1;
                        let mut case = 0u8;
                        for c in 0..8 {
                            case |= (side(c >> 1, i + (c & 1)) as u8) << c;
                        }
                        // The asymptotic decider on the faces with four crossings.
                        let mut joined = 0u8;
                        let ambiguous = AMBIGUOUS[case as usize];
                        let v: [f32; 8] = if ambiguous != 0 {
                            std::array::from_fn(|c| rows4[c >> 1][i + (c & 1)].to_f32())
                        } else {
                            [0.0; 8]
                        };
                        for (f, face) in FACES.iter().enumerate() {
                            if ambiguous & (1 << f) != 0 {
                                // The two cells of a face list its corners in opposite senses (b
                                // and d swap); both forms below are symmetric in b and d, so they
                                // decide alike to the last bit.
                                let [a, b, c, d] = face.map(|c| v[c] as f64);
                                let denom = (a + c) - (b + d);
                                if denom != 0.0 && (a * c - b * d) / denom > self.level as f64 {
                                    joined |= 1 << f;
                                }
                            }
                        }
                        let cell = [i, j, k];
                        for lp in cell_loops(case, joined) {
                            loop_buf.clear();
                            for &(lo, axis) in &lp.edges[..lp.n as usize] {
                                let off = CORNER[lo as usize];
                                let p = [i + off[0], j + off[1], k + off[2]];
                                let axis = axis as usize;
                                let slot = (((p[2] & 1) * ny + p[1]) * nx + p[0]) * 3 + axis;
                                let mut vi = map.index[slot];
                                if vi == u32::MAX {
                                    let (pos, nrm) = self.vertex(p, axis);
                                    vi = part.vertices.len() as u32;
                                    if self.want_ids {
                                        part.edges.push(self.edge_id(p, axis));
                                    }
                                    // x and y edges on the slab's end planes meet the next slab.
                                    let in_plane = ((p[1] * nx + p[0]) * 2 + axis) as u32;
                                    part.shared.push(match (axis, p[2]) {
                                        (2, _) => NOT_SHARED,
                                        (_, z) if z == k_start => in_plane,
                                        (_, z) if z == k_end => in_plane | LAST_PLANE,
                                        _ => NOT_SHARED,
                                    });
                                    part.vertices.push(pos);
                                    part.normals.push(nrm);
                                    map.index[slot] = vi;
                                    map.set[p[2] & 1].push(slot);
                                }
                                loop_buf.push(vi);
                            }
                            let n = loop_buf.len();
                            if let Some(a) = lp.apex {
                                let a = a as usize;
                                for t in 1..n - 1 {
                                    let (p, q) = ((a + t) % n, (a + t + 1) % n);
                                    part.triangles.push([loop_buf[a], loop_buf[q], loop_buf[p]]);
                                }
                                continue;
                            }
                            let (mut pos, mut nrm) = (DVec3::ZERO, DVec3::ZERO);
                            for &vi in &loop_buf {
                                pos += DVec3::from_array(part.vertices[vi as usize]);
                                nrm +=
                                    DVec3::from_array(part.normals[vi as usize].map(|x| x as f64));
                            }
                            let centre = part.vertices.len() as u32;
                            if self.want_ids {
                                part.edges.push(self.centre_id(cell, lp.id as usize));
                            }
                            part.shared.push(NOT_SHARED);
                            part.vertices.push((pos / n as f64).to_array());
                            part.normals
                                .push(nrm.normalize_or_zero().as_vec3().to_array());
                            for t in 0..n {
                                part.triangles
                                    .push([centre, loop_buf[(t + 1) % n], loop_buf[t]]);
                            }
                        }
                    }
                }
            }
            // Plane k is not read again: the next layer of cells reads k + 1 and k + 2.
            map.clear(k & 1);
        }
        part
    }
}
