//! Rays and the ray-box test.

use glam::DVec3;

/// A ray `origin + t * dir`; `dir` has unit length in world space, so `t` is a world distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    /// Where `t = 0` lies.
    pub origin: DVec3,
    /// Unit direction.
    pub dir: DVec3,
}

/// The interval `[t_near, t_far]` (clipped to `[t_min, t_max]`) where `origin + t * dir` lies in
/// the closed axis-aligned box `[lo, hi]`, or `None` when the ray misses it.
///
/// Slab method. A zero direction component is handled on its own (the ray is parallel to that
/// slab: inside or out, no division, so no `0 * inf = NaN`); a ray that grazes an edge or face
/// gets a zero-length interval rather than a miss or a NaN.
#[inline]
pub fn intersect_box(
    origin: [f64; 3],
    dir: [f64; 3],
    lo: [f64; 3],
    hi: [f64; 3],
    t_min: f64,
    t_max: f64,
) -> Option<(f64, f64)> {
    let inv = dir.map(|d| if d == 0.0 { 0.0 } else { 1.0 / d });
    intersect_box_inv(origin, dir, inv, lo, hi, t_min, t_max)
}

/// [`intersect_box`] with the reciprocals of `dir`'s components given (any value where a
/// component is zero): parallel rays share them.
#[inline]
pub fn intersect_box_inv(
    origin: [f64; 3],
    dir: [f64; 3],
    inv: [f64; 3],
    lo: [f64; 3],
    hi: [f64; 3],
    t_min: f64,
    t_max: f64,
) -> Option<(f64, f64)> {
    let mut t0 = t_min;
    let mut t1 = t_max;
    for a in 0..3 {
        if dir[a] == 0.0 {
            if origin[a] < lo[a] || origin[a] > hi[a] {
                return None;
            }
            continue;
        }
        let ta = (lo[a] - origin[a]) * inv[a];
        let tb = (hi[a] - origin[a]) * inv[a];
        let (near, far) = if ta <= tb { (ta, tb) } else { (tb, ta) };
        t0 = t0.max(near);
        t1 = t1.min(far);
        if t0 > t1 {
            return None;
        }
    }
    Some((t0, t1))
}

#[cfg(test)]
mod tests {
    use super::*;

    const LO: [f64; 3] = [-0.5, -0.5, -0.5];
    const HI: [f64; 3] = [9.5, 9.5, 9.5];

    #[test]
    fn axis_parallel_rays_inside_and_outside() {
        let hit = intersect_box(
            [3.0, 4.0, -10.0],
            [0.0, 0.0, 1.0],
            LO,
            HI,
            0.0,
            f64::INFINITY,
        );
        assert_eq!(hit, Some((9.5, 19.5)));
        let miss = intersect_box(
            [10.0, 4.0, -10.0],
            [0.0, 0.0, 1.0],
            LO,
            HI,
            0.0,
            f64::INFINITY,
        );
        assert_eq!(miss, None);
        // Negative zero is still zero: parallel, no NaN.
        let hit = intersect_box(
            [3.0, 4.0, 20.0],
            [-0.0, 0.0, -1.0],
            LO,
            HI,
            0.0,
            f64::INFINITY,
        );
        assert_eq!(hit, Some((10.5, 20.5)));
    }

    #[test]
    fn rays_on_faces_and_edges_hit_without_nan() {
        // Travelling inside the face plane x = -0.5.
        let (a, b) = intersect_box(
            [-0.5, 4.0, -10.0],
            [0.0, 0.0, 1.0],
            LO,
            HI,
            0.0,
            f64::INFINITY,
        )
        .unwrap();
        assert_eq!((a, b), (9.5, 19.5));
        // Along the edge x = y = 9.5.
        let (a, b) = intersect_box(
            [9.5, 9.5, -10.0],
            [0.0, 0.0, 1.0],
            LO,
            HI,
            0.0,
            f64::INFINITY,
        )
        .unwrap();
        assert_eq!((a, b), (9.5, 19.5));
        // A diagonal ray that touches the box at one corner only: zero length, no NaN.
        let s = 1.0 / 2f64.sqrt();
        let (a, b) =
            intersect_box([-1.5, 8.5, 4.0], [s, s, 0.0], LO, HI, 0.0, f64::INFINITY).unwrap();
        assert!((a - b).abs() < 1e-12 && a.is_finite());
    }

    #[test]
    fn origin_inside_clips_to_t_min() {
        let (a, b) = intersect_box([5.0, 5.0, 5.0], [1.0, 0.0, 0.0], LO, HI, 0.0, 100.0).unwrap();
        assert_eq!((a, b), (0.0, 4.5));
    }
}
