//! Contour lines on a 2D image: marching squares with the asymptotic decider, segments joined
//! into open and closed polylines.
//!
//! Points lie on the pixel grid's edges (between pixel centres), linearly interpolated, in
//! `(row, col)` pixel coordinates. Each cell's corners are walked in one fixed order and every
//! segment runs from where that walk leaves the above-level side to where it enters it, so
//! neighbouring cells agree and every polyline keeps the above-level side on the same hand. A
//! saddle cell (two diagonal corners above) connects its above corners when the bilinear
//! interpolant's saddle value is above the level. Cells with a NaN corner draw nothing.

use std::collections::HashMap;

use crate::error::{ensure_param, Result};

/// One contour line.
#[derive(Debug, Clone, PartialEq)]
pub struct Polyline {
    /// `(row, col)` pixel coordinates; a closed line does not repeat its first point.
    pub points: Vec<[f64; 2]>,
    /// Whether the line closes on itself.
    pub closed: bool,
}

/// The contour lines of `values` (`height x width`, row-major) at `level`.
pub fn contours(values: &[f32], width: usize, height: usize, level: f32) -> Result<Vec<Polyline>> {
    ensure_param!(level.is_finite(), "level", "must be finite, got {level}");
    ensure_param!(
        values.len() == width * height,
        "image",
        "has {} values, not {width} x {height}",
        values.len()
    );
    let at = |r: usize, c: usize| values[r * width + c];
    // Crossing point ids: horizontal edge (r, c)-(r, c+1) is 2 (r W + c), vertical (r, c)-(r+1, c) is +1.
    let point = |id: usize| -> [f64; 2] {
        let (cell, vertical) = (id / 2, id % 2 == 1);
        let (r, c) = (cell / width, cell % width);
        let (a, b) = if vertical {
            (at(r, c), at(r + 1, c))
        } else {
            (at(r, c), at(r, c + 1))
        };
        let t = ((level - a) as f64 / (b - a) as f64).clamp(0.0, 1.0);
        if vertical {
            [r as f64 + t, c as f64]
        } else {
            [r as f64, c as f64 + t]
        }
    };
    let mut next: HashMap<usize, usize> = HashMap::new();
    let mut order: Vec<usize> = Vec::new();
    for r in 0..height.saturating_sub(1) {
        for c in 0..width.saturating_sub(1) {
            // Corners in walking order and the edge that follows each.
            let v = [at(r, c), at(r, c + 1), at(r + 1, c + 1), at(r + 1, c)];
            if v.iter().any(|x| x.is_nan()) {
                continue;
            }
            let edges = [
                2 * (r * width + c),
                2 * (r * width + c + 1) + 1,
                2 * ((r + 1) * width + c),
                2 * (r * width + c) + 1,
            ];
            let above = v.map(|x| x > level);
            let mut cross: Vec<(usize, bool)> = Vec::with_capacity(4);
            for e in 0..4 {
                if above[e] != above[(e + 1) % 4] {
                    cross.push((edges[e], above[(e + 1) % 4]));
                }
            }
            let mut link = |from: usize, to: usize| {
                next.insert(from, to);
                order.push(from);
            };
            match cross.len() {
                2 => {
                    let (inn, out) = if cross[0].1 { (0, 1) } else { (1, 0) };
                    link(cross[out].0, cross[inn].0);
                }
                4 => {
                    let [a, b, cc, d] = v.map(|x| x as f64);
                    let denom = (a + cc) - (b + d);
                    let joined = denom != 0.0 && (a * cc - b * d) / denom > level as f64;
                    let first_in = if cross[0].1 { 0 } else { 1 };
                    for m in 0..2 {
                        let inn = (first_in + 2 * m) % 4;
                        let out = (inn + 1) % 4;
                        let target = if joined { (inn + 2) % 4 } else { inn };
                        link(cross[out].0, cross[target].0);
                    }
                }
                _ => {}
            }
        }
    }
    let has_incoming: std::collections::HashSet<usize> = next.values().copied().collect();
    let mut used: std::collections::HashSet<usize> = std::collections::HashSet::new();
    let mut lines = Vec::new();
    let walk = |start: usize, used: &mut std::collections::HashSet<usize>| -> Polyline {
        let mut pts = vec![point(start)];
        let mut id = start;
        used.insert(id);
        let mut closed = false;
        while let Some(&to) = next.get(&id) {
            if to == start {
                closed = true;
                break;
            }
            if !used.insert(to) {
                break;
            }
            pts.push(point(to));
            id = to;
        }
        Polyline {
            points: pts,
            closed,
        }
    };
    // Open lines start where nothing leads in; what is left are loops.
    for &s in &order {
        if !has_incoming.contains(&s) && !used.contains(&s) {
            lines.push(walk(s, &mut used));
        }
    }
    for &s in &order {
        if !used.contains(&s) {
            lines.push(walk(s, &mut used));
        }
    }
    Ok(lines)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_disc_gives_one_closed_line_at_its_radius() {
        let (w, h) = (40usize, 30usize);
        let v: Vec<f32> = (0..w * h)
            .map(|n| {
                let (r, c) = ((n / w) as f32 - 14.3, (n % w) as f32 - 19.7);
                10.0 - (r * r + c * c).sqrt()
            })
            .collect();
        let lines = contours(&v, w, h, 0.0).unwrap();
        assert_eq!(lines.len(), 1);
        assert!(lines[0].closed);
        for p in &lines[0].points {
            let d = ((p[0] - 14.3).powi(2) + (p[1] - 19.7).powi(2)).sqrt();
            assert!((d - 10.0).abs() < 0.05, "{d}");
        }
        // A disc cut by the image border is open.
        let lines = contours(&v, w, h, -12.0).unwrap();
        assert!(lines.iter().all(|l| !l.closed));
    }
}
