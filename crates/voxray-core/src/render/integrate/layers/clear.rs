//! The transparent blocks of a layer and the runs of samples through them: what lets a
//! layered render jump over the samples where a layer adds nothing.

use super::field::Walk;

/// The transparent blocks of a layer (see [`crate::minmax`] for what a block answers for).
pub(crate) struct Clear {
    pub blocks: [usize; 3],
    pub last: [usize; 3],
    pub clear: Vec<bool>,
    /// The highest cell corner per axis (`n - 2`, at least 0).
    pub top: [f32; 3],
}

/// `floor(x)` as an integer (saturating), without the library call that `f32::floor` is on
/// baseline x86_64.
#[inline(always)]
fn floor_to_int(x: f32) -> i64 {
    let i = x as i64;
    if (i as f32) > x {
        i - 1
    } else {
        i
    }
}

/// Most blocks one run of [`Clear::last_alike`] goes through: clear ones (all skipped), and
/// ones read (fewer: a ray may stop or meet its surface inside them, the rest looked up for
/// nothing).
pub(super) const CLEAR_RUN_BLOCKS: usize = 16;
pub(super) const READ_RUN_BLOCKS: usize = 4;

/// A margin, in samples, that keeps a jump short of where rounding could put a boundary.
pub(super) const JUMP_MARGIN: f32 = 0.01;

impl Clear {
    /// The block of layer index position `q` (inside the box).
    #[inline(always)]
    pub(super) fn block(&self, q: [f32; 3]) -> [usize; 3] {
        let axis = |c: usize| {
            // Clamped as `to_index` asks (a NaN becomes 0): `clamp` and a saturating cast
            // cost more than the rest of a sample here.
            let x = if q[c] > 0.0 { q[c] } else { 0.0 };
            let x = if x < self.top[c] { x } else { self.top[c] };
            let corner = crate::sampling::to_index(x) as usize;
            (corner >> crate::minmax::BLOCK_SHIFT).min(self.last[c])
        };
        [axis(0), axis(1), axis(2)]
    }

    /// Whether the sample at layer index position `q` (inside the box) is transparent.
    #[inline(always)]
    pub(super) fn at(&self, q: [f32; 3]) -> bool {
        let b = self.block(q);
        self.clear[(b[2] * self.blocks[1] + b[1]) * self.blocks[0] + b[0]]
    }

    /// The last sample from `j` on (in block `b`) before the ray reaches a block that is not
    /// alike `b` (clear where `b` is not, or the other way), through at most `blocks`
    /// blocks: runs that end at every block face would be re-planned every few samples. A
    /// sample that rounding puts over a face into an unlike block is one that a clear block
    /// leaves transparent or a run reads to no effect, as for one block.
    pub(super) fn last_alike(&self, w: &Walk, j: i64, b: [usize; 3], blocks: usize) -> i64 {
        let at = |b: [usize; 3]| self.clear[(b[2] * self.blocks[1] + b[1]) * self.blocks[0] + b[0]];
        let state = at(b);
        // Block by block along the ray (a 3D DDA): per axis, the sample at which the ray
        // crosses the next face, each found afresh from the face (no sums that drift).
        let side = (1usize << crate::minmax::BLOCK_SHIFT) as f32;
        let face = |c: usize, bc: usize| -> f32 {
            let d = w.dq[c];
            let at = if d > 0.0 && bc < self.last[c] {
                (bc + 1) as f32 * side
            } else if d < 0.0 && bc > 0 {
                bc as f32 * side
            } else {
                return f32::INFINITY;
            };
            // Rounding the product by the inverse step (a few ulps) stays inside the margin.
            (at - w.start(c)) * w.inv[c]
        };
        let mut b = b;
        let mut to = [face(0, b[0]), face(1, b[1]), face(2, b[2])];
        let mut n = 1;
        loop {
            let c = if to[0] <= to[1] && to[0] <= to[2] {
                0
            } else if to[1] <= to[2] {
                1
            } else {
                2
            };
            let t = to[c];
            if t == f32::INFINITY {
                // No face ahead: the block lasts for good.
                return i64::MAX;
            }
            if n < blocks {
                if w.dq[c] > 0.0 {
                    b[c] += 1;
                } else {
                    b[c] -= 1;
                }
                if at(b) == state {
                    to[c] = face(c, b[c]);
                    n += 1;
                    continue;
                }
            }
            return floor_to_int(t - JUMP_MARGIN).max(j);
        }
    }
}
