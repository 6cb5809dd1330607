//! Block footprints for parallel rays: MIP and MinIP in object order (blocks best first, each
//! visited only on the pixels its footprint covers), and where DVR rays first meet a visible
//! block.
//!
//! The ray-order walk ([`crate::render::traversal`]) pays a DDA step for every block a ray
//! crosses, kept or not. Here a tile of pixels goes through the blocks whose image footprint
//! meets it, in order of decreasing maximum (increasing minimum for MinIP): a block costs one
//! comparison on each pixel whose running extreme it cannot beat, and the tile stops as soon
//! as no remaining block can beat any of its pixels.
//!
//! The answer is the one the ray-order walk and the plain loop give, depth included, whatever
//! the order: a sample is skipped only when its block's bound is worse than the running
//! extreme, or equal to it and the sample no earlier than the holder, and the running extreme
//! only grows (shrinks) toward the ray's true extreme, so no skipped sample could have been it.
//! Samples near a block face are assigned to a block with the walk's tolerance
//! ([`Walk::samples_in`]), so each is visited with a block that holds it.
//!
//! For DVR the same footprints, front to back, give each ray the first sample in a visible
//! block: every sample before it lies in blocks the transfer function leaves transparent,
//! which the walk would skip anyway, so starting there changes no pixel.

use glam::{DMat3, DVec3};
use rayon::prelude::*;

use crate::camera::ResolvedCamera;
use crate::minmax::MinMaxGrid;
use crate::render::span::Span;
use crate::render::traversal::Walk;
use crate::volume::Geometry;

/// One block as the object-order pass sees it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Piece {
    /// The block's bound: its maximum (MIP) or minimum (MinIP).
    pub edge: f32,
    /// The positions it answers for, in the sampler's index space (relative to its offset);
    /// blocks on the grid's faces reach to infinity, as the clamped cells do.
    pub lo: [f32; 3],
    pub hi: [f32; 3],
    /// Pixels whose rays can meet it: columns `c0..=c1`, rows `r0..=r1`.
    pub rect: [usize; 4],
}

/// The order of [`Footprints::build`]'s lists as one integer: `key` (by `total_cmp`), then
/// `rank`, then the piece's number, which the low 32 bits keep.
fn sort_key(key: f32, rank: i64, piece: u32) -> u128 {
    // `total_cmp`'s order: flip the magnitude bits of negatives, then the sign bit of all.
    let bits = key.to_bits() as i32;
    let ordered = ((bits ^ (((bits >> 31) as u32) >> 1) as i32) as u32) ^ 0x8000_0000;
    // Ranks are sums of three block coordinates (within +-2^40 by far).
    let rank = (rank + (1 << 62)) as u64;
    (ordered as u128) << 96 | (rank as u128) << 32 | piece as u128
}

/// Per tile, the blocks that can matter to it, best first.
pub(crate) struct Footprints {
    pieces: Vec<Piece>,
    /// For tile `t`, indices into `pieces`.
    lists: Vec<Vec<u32>>,
}

/// Where the footprints are drawn: the fine blocks of a brick of the volume, and the image's
/// tiles.
pub(crate) struct Layout<'g> {
    /// The brick's fine min/max grid.
    pub mm: &'g MinMaxGrid,
    /// Global index of the brick's voxel `(0, 0, 0)`.
    pub offset: [usize; 3],
    /// `[nx, ny, nz]` of the whole volume.
    pub global_dims: [usize; 3],
    /// Placement of the whole volume.
    pub geometry: &'g Geometry,
    /// Tile side in pixels, and tiles across and down.
    pub tile: usize,
    pub tiles: [usize; 2],
}

impl Footprints {
    /// The lists for MIP (`MAX`) or MinIP: every block but those bounded by the volume's least
    /// (greatest) value, best bound first, nearer first among equals. `camera` must be
    /// orthographic.
    pub(crate) fn extremes<const MAX: bool>(layout: &Layout<'_>, camera: &ResolvedCamera) -> Self {
        // The volume's least (MIP) or greatest (MinIP) value. A block bounded by it holds that
        // value only, and can only matter on a ray whose every sample equals it; that ray's
        // first sample, which each pixel probes before any block, already holds it.
        let floor = layout.mm.ranges.iter().fold(
            if MAX {
                f32::INFINITY
            } else {
                f32::NEG_INFINITY
            },
            |m, r| if MAX { m.min(r.0) } else { m.max(r.1) },
        );
        Self::build(layout, camera, |_, r| {
            let edge = if MAX { r.1 } else { r.0 };
            // NaN blocks have the bound +-inf, so the key is never NaN.
            (edge != floor).then_some((edge, if MAX { -edge } else { edge }))
        })
    }

    /// The lists for first hits: the blocks `visible(id)` accepts, front to back.
    pub(crate) fn visible(
        layout: &Layout<'_>,
        camera: &ResolvedCamera,
        visible: impl Fn(usize) -> bool + Sync,
    ) -> Self {
        Self::build(layout, camera, |id, _| visible(id).then_some((0.0, 0.0)))
    }

    /// Per tile, the blocks `select(id, range)` gives an `(edge, key)`, ordered by key, then
    /// front to back along the rays, then by id.
    fn build(
        layout: &Layout<'_>,
        camera: &ResolvedCamera,
        select: impl Fn(usize, (f32, f32)) -> Option<(f32, f32)> + Sync,
    ) -> Self {
        debug_assert!(!camera.perspective);
        let &Layout {
            mm,
            offset,
            global_dims,
            geometry,
            tile,
            tiles: [tiles_x, tiles_y],
        } = layout;
        let to_world = geometry.index_to_world_linear();
        let origin = DVec3::from_array(geometry.origin);
        // World point -> (u, v, depth) in the camera frame; exact for any non-degenerate frame.
        let frame = DMat3::from_cols(camera.right, camera.up, camera.forward).inverse();
        let (w, h) = (camera.width as f64, camera.height as f64);
        // The camera-frame (u, v) of index point i is affine in i: q0 + m i. Over a box, each
        // row of m reaches its extremes at the corner each term picks, so no corner needs
        // projecting.
        let (m, q0) = (frame * to_world, frame * (origin - camera.eye));
        let extent = |row: DVec3, lo: &[f64; 3], hi: &[f64; 3]| {
            (0..3).fold((0.0, 0.0), |(a, b): (f64, f64), k| {
                let (p, q) = (row[k] * lo[k], row[k] * hi[k]);
                (a + p.min(q), b + p.max(q))
            })
        };
        let sh = mm.shift;
        let nb = mm.blocks;
        let largest = global_dims.iter().fold(1.0f64, |m, &n| m.max(n as f64));
        let slack = 1e-3 + 64.0 * f32::EPSILON as f64 * largest;
        // The rays' direction in index space: along it a block's rank orders blocks front to
        // back.
        let dir = to_world.inverse() * camera.forward;
        // The blocks of each slab along z in parallel, gathered in slab order: the pieces are
        // numbered as a serial loop numbers them.
        let slab = |bz: usize| {
            let mut found = Vec::new();
            for by in 0..nb[1] {
                for bx in 0..nb[0] {
                    let b = [bx, by, bz];
                    let id = (bz * nb[1] + by) * nb[0] + bx;
                    let r = mm.ranges[id];
                    let Some((edge, key)) = select(id, r).filter(|_| r.0 <= r.1) else {
                        continue;
                    };
                    let mut lo = [0f32; 3];
                    let mut hi = [0f32; 3];
                    let mut flo = [0f64; 3];
                    let mut fhi = [0f64; 3];
                    for a in 0..3 {
                        lo[a] = if b[a] == 0 {
                            f32::NEG_INFINITY
                        } else {
                            (b[a] << sh) as f32
                        };
                        hi[a] = if b[a] >= mm.last[a] {
                            f32::INFINITY
                        } else {
                            ((b[a] + 1) << sh) as f32
                        };
                        // Samples lie inside the global box: clamp the footprint to it, with
                        // room for the rounding of sample positions (f32, index units).
                        let o = offset[a] as f64;
                        flo[a] = (lo[a] as f64 + o).max(-0.5) - slack;
                        fhi[a] = (hi[a] as f64 + o).min(global_dims[a] as f64 - 0.5) + slack;
                    }
                    let (u0, u1) = extent(m.row(0), &flo, &fhi);
                    let (v0, v1) = extent(m.row(1), &flo, &fhi);
                    let col = |u: f64| (q0.x + u) / camera.pixel + w / 2.0 - 0.5;
                    let row = |v: f64| h / 2.0 - 0.5 - (q0.y + v) / camera.pixel;
                    let (c0, c1, r0, r1) = (col(u0), col(u1), row(v1), row(v0));
                    // A pixel's ray meets the box only if its centre lies in the projection
                    // (of the box grown by the slack); one pixel more for the projection's own
                    // rounding.
                    let (c0, c1) = ((c0 - 1.0).floor().max(0.0), (c1 + 1.0).ceil().min(w - 1.0));
                    let (r0, r1) = ((r0 - 1.0).floor().max(0.0), (r1 + 1.0).ceil().min(h - 1.0));
                    if c0 > c1 || r0 > r1 {
                        continue;
                    }
                    // Front to back along the rays (see `block::front_to_back`): among equal
                    // bounds, the nearer block first, so that ties settle early.
                    let rank: f64 = (0..3)
                        .map(|a| (b[a] as f64) * dir[a].signum() * (dir[a] != 0.0) as u8 as f64)
                        .sum();
                    found.push((
                        key,
                        rank as i64,
                        Piece {
                            edge,
                            lo,
                            hi,
                            rect: [c0 as usize, c1 as usize, r0 as usize, r1 as usize],
                        },
                    ));
                }
            }
            found
        };
        let slabs: Vec<Vec<(f32, i64, Piece)>> = (0..nb[2]).into_par_iter().map(slab).collect();
        let total: usize = slabs.iter().map(Vec::len).sum();
        let mut order: Vec<u128> = Vec::with_capacity(total);
        let mut pieces = Vec::with_capacity(total);
        for (key, rank, piece) in slabs.into_iter().flatten() {
            order.push(sort_key(key, rank, pieces.len() as u32));
            pieces.push(piece);
        }
        order.sort_unstable();
        // Each tile's list sized first, then filled in order.
        let tiles_of = |p: &Piece| {
            let [c0, c1, r0, r1] = p.rect;
            (r0 / tile..=r1 / tile)
                .flat_map(move |ty| (c0 / tile..=c1 / tile).map(move |tx| ty * tiles_x + tx))
        };
        let mut sizes = vec![0usize; tiles_x * tiles_y];
        for p in &pieces {
            for t in tiles_of(p) {
                sizes[t] += 1;
            }
        }
        let mut lists: Vec<Vec<u32>> = sizes.iter().map(|&n| Vec::with_capacity(n)).collect();
        for &k in &order {
            let p = k as u32;
            for t in tiles_of(&pieces[p as usize]) {
                lists[t].push(p);
            }
        }
        Footprints { pieces, lists }
    }

    /// The pieces listed for tile `t`, in order.
    pub(crate) fn listed(&self, t: usize) -> impl Iterator<Item = &Piece> + '_ {
        self.lists[t].iter().map(|&p| &self.pieces[p as usize])
    }

    /// Whether no listed block's footprint meets tile `t`: for first hits, that no ray of
    /// the tile meets a visible block.
    pub(crate) fn misses(&self, t: usize) -> bool {
        self.lists[t].is_empty()
    }

    /// How many listed blocks meet tile `t`: a rough measure of its rays' work, to schedule
    /// the heaviest first.
    pub(crate) fn weight(&self, t: usize) -> usize {
        self.lists[t].len()
    }

    /// For each pixel of tile `t` (rows from `r0`, columns `c0..c0 + cols`, spans row-major,
    /// `None` for a miss), the first sample that lies in a listed block, or the span's `j1`
    /// when none does. The lists run front to back, and a ray meets blocks in that order, so
    /// the first listed block that holds samples of a ray holds its first such sample.
    pub(crate) fn first_hits(
        &self,
        t: usize,
        (r0, c0): (usize, usize),
        cols: usize,
        spans: &[Option<Span>],
        offset: [f32; 3],
        vector: bool,
    ) -> Vec<i64> {
        debug_assert!(cols <= 64);
        let mut first: Vec<i64> = spans.iter().map(|s| s.map_or(0, |s| s.j1)).collect();
        let walks: Vec<Option<Walk>> = spans
            .iter()
            .map(|s| s.as_ref().map(|s| Walk::new(s, offset)))
            .collect();
        let rows = spans.len() / cols.max(1);
        // The pixels still open, a bit per column in each row: a block's rectangle visits
        // only those, not every pixel it covers.
        let mut open: Vec<u64> = (0..rows)
            .map(|r| {
                (0..cols)
                    .filter(|&c| spans[r * cols + c].is_some_and(|s| s.j1 > s.j0))
                    .fold(0u64, |m, c| m | 1 << c)
            })
            .collect();
        let mut left: u32 = open.iter().map(|m| m.count_ones()).sum();
        let bits_below = |n: usize| if n >= 64 { u64::MAX } else { (1u64 << n) - 1 };
        // Eight rays at a time where the vector kernels run (the rays of a tile are parallel);
        // otherwise the one-ray test, which the vector one equals.
        #[cfg(all(target_arch = "x86_64", feature = "simd"))]
        let lanes = crate::render::traversal::Walks::new(spans, &walks, vector);
        #[cfg(not(all(target_arch = "x86_64", feature = "simd")))]
        let _ = vector;
        for &p in &self.lists[t] {
            if left == 0 {
                break;
            }
            let piece = &self.pieces[p as usize];
            let [pc0, pc1, pr0, pr1] = piece.rect;
            let (ca, cb) = (pc0.max(c0), (pc1 + 1).min(c0 + cols));
            if ca >= cb {
                continue;
            }
            let seg = bits_below(cb - c0) & !bits_below(ca - c0);
            for row in pr0.max(r0)..(pr1 + 1).min(r0 + rows) {
                let r = row - r0;
                #[cfg(all(target_arch = "x86_64", feature = "simd"))]
                if let Some(lanes) = &lanes {
                    let m = open[r] & seg;
                    for base in (0..cols).step_by(8) {
                        let want = (m >> base) as u32 & 0xFF;
                        if want == 0 {
                            continue;
                        }
                        // SAFETY: `Walks::new` checked AVX2; lanes `r cols + base ..+ 8` lie
                        // within the rays plus eight.
                        let (hits, starts) =
                            unsafe { lanes.samples_in8(r * cols + base, piece.lo, piece.hi) };
                        let mut hits = hits & want;
                        while hits != 0 {
                            let l = hits.trailing_zeros() as usize;
                            hits &= hits - 1;
                            first[r * cols + base + l] = starts[l] as i64;
                            open[r] &= !(1u64 << (base + l));
                            left -= 1;
                        }
                    }
                    continue;
                }
                let mut m = open[r] & seg;
                while m != 0 {
                    let c = m.trailing_zeros() as usize;
                    m &= m - 1;
                    let i = r * cols + c;
                    let (Some(span), Some(walk)) = (&spans[i], &walks[i]) else {
                        continue;
                    };
                    let (ja, jb) = walk.samples_in(span, piece.lo, piece.hi);
                    if ja < jb {
                        first[i] = ja;
                        open[r] &= !(1u64 << c);
                        left -= 1;
                    }
                }
            }
        }
        first
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The packed key orders as `(key.total_cmp, rank, piece)` does.
    #[test]
    fn sort_keys_order_as_the_comparisons() {
        let keys = [
            f32::NEG_INFINITY,
            -3.5,
            -1e-30,
            -0.0,
            0.0,
            1e-30,
            2.0,
            2.5,
            255.0,
            f32::INFINITY,
        ];
        let mut items = Vec::new();
        let mut n = 0u32;
        for &k in &keys {
            for rank in [-70_000i64, -3, 0, 5, 1 << 30] {
                for _ in 0..2 {
                    items.push((k, rank, n));
                    n = n.wrapping_mul(2_654_435_761).wrapping_add(12_345);
                }
            }
        }
        let mut by_cmp = items.clone();
        by_cmp.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let mut by_key = items.clone();
        by_key.sort_by_key(|&(k, r, p)| sort_key(k, r, p));
        assert_eq!(by_cmp, by_key);
        for &(k, r, p) in &items {
            assert_eq!(sort_key(k, r, p) as u32, p);
        }
    }
}
