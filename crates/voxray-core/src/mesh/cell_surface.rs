//! One cell's surface, assembled from its faces (see [`super::marching_cubes`]'s module
//! comment for why): the loops a cell of given corner signs and decider verdicts holds, in a
//! table built on first use.

/// Corners of a cell: bit 0 is +x, bit 1 is +y, bit 2 is +z.
pub(super) const CORNER: [[usize; 3]; 8] = [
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
pub(super) const FACES: [[usize; 4]; 6] = [
    [0, 4, 6, 2], // -x
    [1, 3, 7, 5], // +x
    [0, 1, 5, 4], // -y
    [2, 6, 7, 3], // +y
    [0, 2, 3, 1], // -z
    [4, 5, 7, 6], // +z
];

/// One loop of a cell's surface: its crossing edges in order, each as (lower corner, axis),
/// and how it is triangulated: a fan from loop vertex `apex`, or (`None`) around a centre
/// vertex of its own, numbered `id` among the cell's loops.
#[derive(Debug, Clone, Copy)]
pub(super) struct CellLoop {
    pub(super) edges: [(u8, u8); 12],
    pub(super) n: u8,
    pub(super) apex: Option<u8>,
    pub(super) id: u8,
}

/// Per case, the faces with four crossings, where the asymptotic decider chooses.
pub(super) const AMBIGUOUS: [u8; 256] = {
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

/// The most triangles one cell makes (checked when the table is built).
const MAX_TRIS: usize = 16;

/// A cell's loops and what they add to the mesh, inline so that a cell reads one entry.
#[derive(Debug, Clone)]
pub(super) struct CellSurface {
    /// Triangles: `n - 2` per fanned loop, `n` per loop around a centre.
    pub(super) triangles: u8,
    /// Loops around a centre vertex of their own.
    pub(super) centres: u8,
    n_edges: u8,
    /// Every loop's edges, loop after loop.
    edges: [(u8, u8); 12],
    /// Triangles by their corners' cell edges (numbered by [`edge_number`]), or `CENTRE + c`
    /// for the centre of the `c`-th loop that has one: fans loop by loop, counterclockwise
    /// from the side of lower values.
    tris: [[u8; 3]; MAX_TRIS],
    /// The loops, for the rare cells with a centre vertex.
    pub(super) loops: Vec<CellLoop>,
}

impl CellSurface {
    pub(super) fn edges(&self) -> &[(u8, u8)] {
        &self.edges[..self.n_edges as usize]
    }

    pub(super) fn tris(&self) -> &[[u8; 3]] {
        &self.tris[..self.triangles as usize]
    }

    /// The first four entries of the triangle list, whatever the count (entries past it
    /// name edge 0).
    pub(super) fn tris4(&self) -> &[[u8; 3]; 4] {
        self.tris.first_chunk().unwrap_or(&[[0; 3]; 4])
    }
}

impl Default for CellSurface {
    fn default() -> Self {
        CellSurface {
            triangles: 0,
            centres: 0,
            n_edges: 0,
            edges: [(0, 0); 12],
            tris: [[0; 3]; MAX_TRIS],
            loops: Vec::new(),
        }
    }
}

/// What most cells need of their [`CellSurface`], in 16 bytes: up to four triangles (by
/// cell edge) and no centre.
#[derive(Debug, Clone, Copy, Default)]
#[repr(C, align(16))]
pub(super) struct QuickSurface {
    /// The first four triangles (entries past the count name edge 0).
    pub(super) tris: [[u8; 3]; 4],
    pub(super) triangles: u8,
    pub(super) centres: u8,
}

impl QuickSurface {
    /// Whether this is the whole surface: at most four triangles, no centre.
    #[inline]
    pub(super) fn suffices(&self) -> bool {
        self.triangles <= 4 && self.centres == 0
    }
}

/// The tables, by [`surface_index`]: the surfaces; their quick forms (the fill pass's
/// usual reading, 256 KiB); and each entry's triangles and centres (the counting pass's,
/// 32 KiB). Entries without a decider verdict (most cells) come first, side by side.
struct Tables {
    surfaces: Vec<CellSurface>,
    quick: Vec<QuickSurface>,
    counts: Vec<[u8; 2]>,
}

fn tables() -> &'static Tables {
    static TABLES: std::sync::OnceLock<Tables> = std::sync::OnceLock::new();
    TABLES.get_or_init(|| {
        let mut t = vec![CellSurface::default(); 256 * 64];
        for case in 0..256usize {
            let amb = AMBIGUOUS[case];
            // Every subset of the ambiguous faces.
            let mut sub = amb;
            loop {
                let loops = assemble(case as u8, sub);
                let (edges, tris) = flatten(&loops);
                assert!(
                    tris.len() <= MAX_TRIS && edges.len() <= 12,
                    "a cell's surface fits"
                );
                let entry = &mut t[surface_index(case as u8, sub) as usize];
                entry.triangles = tris.len() as u8;
                entry.centres = loops.iter().filter(|lp| lp.apex.is_none()).count() as u8;
                entry.n_edges = edges.len() as u8;
                entry.edges[..edges.len()].copy_from_slice(&edges);
                for (to, tri) in entry.tris.iter_mut().zip(&tris) {
                    *to = tri.map(|v| {
                        if v < CENTRE {
                            edge_number(edges[v as usize])
                        } else {
                            v
                        }
                    });
                }
                entry.loops = loops;
                if sub == 0 {
                    break;
                }
                sub = (sub - 1) & amb;
            }
        }
        let counts = t.iter().map(|c| [c.triangles, c.centres]).collect();
        let quick = t
            .iter()
            .map(|c| QuickSurface {
                tris: c.tris4().to_owned(),
                triangles: c.triangles,
                centres: c.centres,
            })
            .collect();
        Tables {
            surfaces: t,
            quick,
            counts,
        }
    })
}

/// Where [`all_surfaces`] holds the surface of a cell of corner signs `case` whose ambiguous
/// faces join their above-level corners where `joined` has the face's bit.
#[inline]
pub(super) fn surface_index(case: u8, joined: u8) -> u16 {
    (joined & AMBIGUOUS[case as usize]) as u16 * 256 + case as u16
}

/// Every cell surface, by [`surface_index`], from a table built on first use.
pub(super) fn all_surfaces() -> &'static [CellSurface] {
    &tables().surfaces
}

/// Every cell surface's [`QuickSurface`], by [`surface_index`].
pub(super) fn quick_surfaces() -> &'static [QuickSurface] {
    &tables().quick
}

/// `[triangles, centres]` of every cell surface, by [`surface_index`].
pub(super) fn cell_counts_table() -> &'static [[u8; 2]] {
    &tables().counts
}

/// Where the first centre goes in a cell's vertex list: after its 12 edges.
pub(super) const CENTRE: u8 = 12;

/// A cell edge `(lower corner, axis)` as a number below 12: the four edges along x first
/// (by their y and z sides), then those along y (by x and z), then along z (by x and y).
pub(super) const fn edge_number((lo, axis): (u8, u8)) -> u8 {
    let (x, y, z) = (lo & 1, lo >> 1 & 1, lo >> 2 & 1);
    match axis {
        0 => y + 2 * z,
        1 => 4 + x + 2 * z,
        _ => 8 + x + 2 * y,
    }
}

/// Per edge number, the x of the edge's lower corner: 0 for the edges along x, else the
/// number's lowest bit.
pub(super) const EDGE_DX: [usize; 12] = [0, 0, 0, 0, 0, 1, 0, 1, 0, 1, 0, 1];

/// Per edge number, the edge `(lower corner, axis)`: [`edge_number`]'s inverse.
pub(super) const EDGES: [(u8, u8); 12] = {
    let mut out = [(0u8, 0u8); 12];
    let mut lo = 0;
    while lo < 8 {
        let mut axis = 0;
        while axis < 3 {
            if lo & (1 << axis) == 0 {
                out[edge_number((lo, axis)) as usize] = (lo, axis);
            }
            axis += 1;
        }
        lo += 1;
    }
    out
};

/// The loops' edges in one list, and their triangles over it.
fn flatten(loops: &[CellLoop]) -> (Vec<(u8, u8)>, Vec<[u8; 3]>) {
    let mut edges = Vec::new();
    let mut tris = Vec::new();
    let mut centre = CENTRE;
    for lp in loops {
        let n = lp.n as usize;
        let at = |k: usize| (edges.len() + k % n) as u8;
        match lp.apex {
            Some(a) => {
                let a = a as usize;
                for q in 1..n - 1 {
                    tris.push([at(a), at(a + q + 1), at(a + q)]);
                }
            }
            None => {
                for q in 0..n {
                    tris.push([centre, at(q + 1), at(q)]);
                }
                centre += 1;
            }
        }
        edges.extend_from_slice(&lp.edges[..n]);
    }
    (edges, tris)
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
