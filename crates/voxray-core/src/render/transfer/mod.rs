//! Transfer functions: value (and gradient magnitude) -> colour and opacity, as lookup tables.
//!
//! - [`TransferFunction`]: piecewise-linear RGBA over the value, in data units, read through
//!   one kind of table (`StepTable`: interpolated, as many entries as its narrowest piece
//!   needs, its opacity corrected for one sample length).
//! - [`Curve`]: a piecewise-linear factor in `[0, 1]`, used to modulate opacity by the
//!   gradient magnitude.
//! - [`TransferFunction2D`]: RGBA over (value, gradient magnitude), from rectangles as in
//!   ParaView's 2D transfer function editor; picks out boundaries between materials.
//! - [`PreIntegrated`]: the colour and opacity of a whole ray segment whose ends hold two given
//!   values, assuming the value varies linearly between them (Engel, Kraus and Ertl 2001); a
//!   sharp transfer function then no longer shows the sample slabs.
//! - [`AlphaRange`]: the largest opacity over any value range in constant time, for skipping.

mod preintegrated;

pub use preintegrated::PreIntegrated;

use crate::error::{ensure_param, Result};

/// The most entries a transfer-function table has (fine enough for 16-bit data over its range).
pub const LUT_SIZE: usize = 65536;

/// Entries of a [`PreIntegrated`] running integral.
pub const PREINTEGRATION_BINS: usize = 8192;

/// Value bins and gradient bins of a [`TransferFunction2D`] table.
pub const TABLE_2D: [usize; 2] = [512, 256];

/// Evenly spaced table entries over `[lo, lo + (n - 1) / scale]`, nearest-entry lookup.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Axis {
    lo: f32,
    scale: f32,
    n: usize,
}

impl Axis {
    fn new(lo: f32, hi: f32, n: usize) -> Self {
        let span = (hi - lo).max(f32::MIN_POSITIVE);
        Axis {
            lo,
            scale: (n - 1) as f32 / span,
            n,
        }
    }

    /// The value at entry `k`.
    fn value(&self, k: usize) -> f32 {
        self.lo + k as f32 / self.scale
    }

    /// The entry at or below `v` and the fraction to the next, clamped into the table (the
    /// last entry reads as entry `n - 2` at fraction 1); NaN maps to entry 0.
    #[inline(always)]
    pub(crate) fn bracket(&self, v: f32) -> (usize, f32) {
        let last = (self.n - 1) as f32;
        let x = (v - self.lo) * self.scale;
        let x = if x > 0.0 { x } else { 0.0 };
        let x = if x < last { x } else { last };
        // SAFETY: x is in [0, n - 1] (a NaN failed `x > 0` and became 0), n <= LUT_SIZE.
        let k = unsafe { x.to_int_unchecked::<i32>() } as usize;
        let k = k.min(self.n.saturating_sub(2));
        (k, x - k as f32)
    }

    /// The entry nearest `v`, clamped at the ends; monotone in `v`. NaN maps to entry 0.
    #[inline(always)]
    pub(crate) fn index(&self, v: f32) -> usize {
        ((v - self.lo) * self.scale + 0.5)
            .max(0.0)
            .min((self.n - 1) as f32) as usize
    }
}

fn check_rgba(c: &[f32; 4]) -> Result<()> {
    ensure_param!(
        c.iter().all(|x| x.is_finite() && (0.0..=1.0).contains(x)),
        "transfer_function",
        "colours and opacities must be in [0, 1], got {c:?}"
    );
    Ok(())
}

/// Linear interpolation of sorted control points at `v`; the end points hold beyond the ends.
fn interpolate<const N: usize>(points: &[(f32, [f32; N])], v: f32) -> [f32; N] {
    let i = points.partition_point(|p| p.0 <= v);
    if i == 0 {
        points[0].1
    } else if i == points.len() {
        points[points.len() - 1].1
    } else {
        let (a, b) = (points[i - 1], points[i]);
        let t = if b.0 > a.0 {
            (v - a.0) / (b.0 - a.0)
        } else {
            1.0
        };
        std::array::from_fn(|c| a.1[c] + (b.1[c] - a.1[c]) * t)
    }
}

fn check_points<const N: usize>(points: &[(f32, [f32; N])], name: &'static str) -> Result<()> {
    ensure_param!(!points.is_empty(), name, "needs at least one control point");
    for (v, _) in points {
        ensure_param!(v.is_finite(), name, "values must be finite, got {v}");
    }
    for w in points.windows(2) {
        ensure_param!(
            w[0].0 <= w[1].0,
            name,
            "control points must be in increasing value order"
        );
    }
    Ok(())
}

/// A piecewise-linear RGBA transfer function in data units, read through a [`StepTable`].
#[derive(Debug, Clone)]
pub struct TransferFunction {
    points: Vec<(f32, [f32; 4])>,
    /// The table of one reference step, built on first use: the renders read their own
    /// per-step tables ([`Self::for_step`]) and the Python package converts the function on
    /// every call, so a table built each time would mostly be wasted.
    table: std::sync::OnceLock<StepTable>,
}

/// The table follows from the points.
impl PartialEq for TransferFunction {
    fn eq(&self, other: &Self) -> bool {
        self.points == other.points
    }
}

impl TransferFunction {
    /// From control points `(value, [r, g, b, a])` in increasing value order; below the first
    /// and above the last point the end colours hold.
    pub fn from_points(points: &[(f32, [f32; 4])]) -> Result<Self> {
        check_points(points, "transfer_function")?;
        for (_, c) in points {
            check_rgba(c)?;
        }
        Ok(TransferFunction {
            points: points.to_vec(),
            table: std::sync::OnceLock::new(),
        })
    }

    /// The table of one reference step, straight colour, built on first use.
    fn table(&self) -> &StepTable {
        self.table
            .get_or_init(|| StepTable::new(&self.points, 1.0, false))
    }

    /// The values of the first and the last control point.
    fn span(&self) -> (f32, f32) {
        (self.points[0].0, self.points[self.points.len() - 1].0)
    }

    /// RGBA at `v` (the table interpolated, clamped at the ends; NaN is transparent).
    #[inline(always)]
    pub fn lookup(&self, v: f32) -> [f32; 4] {
        self.table().lookup(v)
    }

    /// RGBA at `v` from the control points, at the nearest of [`LUT_SIZE`] even steps over
    /// the function's span: the grid [`PreIntegrated`] reads (NaN is transparent).
    pub(crate) fn lookup_on_grid(&self, v: f32) -> [f32; 4] {
        if v.is_nan() {
            return [0.0; 4];
        }
        let (lo, hi) = self.span();
        let fine = Axis::new(lo, hi, LUT_SIZE);
        interpolate(&self.points, fine.value(fine.index(v)))
    }

    /// The table for samples that stand for `ratio` reference steps: opacity corrected to
    /// `1 - (1 - a)^ratio`, colour premultiplied by it when `premultiply`.
    pub(crate) fn for_step(&self, ratio: f32, premultiply: bool) -> StepTable {
        StepTable::new(&self.points, ratio, premultiply)
    }

    /// The skipping structure: the largest opacity over any value range. Rebuilt on every
    /// change of the function; it must stay cheap (benchmarks time it).
    pub fn alpha_range(&self) -> AlphaRange {
        self.table().alpha_range()
    }

    /// Build what a render of this function builds for samples `ratio` reference steps long
    /// (the two compact tables and the skipping structure over them), for timing.
    #[doc(hidden)]
    pub fn build_render_tables(&self, ratio: f32) -> f32 {
        let base = self.for_step(1.0, false);
        let interior = self.for_step(ratio, true);
        base.alpha_range().max_alpha(0.0, 1.0) + interior.lookup(0.5)[3]
    }
}

/// Entries a [`StepTable`] gives the narrowest piece of its function, at least.
const STEP_TABLE_PER_PIECE: f32 = 64.0;

/// A transfer function's table for one sample length, read by linear interpolation.
///
/// A table of [`LUT_SIZE`] entries (a megabyte) would be too large to stay in cache, and a
/// ray reads it at random; this one has as few entries as keep the narrowest
/// linear piece of the function [`STEP_TABLE_PER_PIECE`] entries wide (at least 1024, at
/// most [`LUT_SIZE`]), so it usually fits the first cache levels, and interpolation makes it
/// exact on every piece except in the entry that holds a control point.
#[derive(Debug, Clone)]
pub(crate) struct StepTable {
    axis: Axis,
    lut: Vec<glam::Vec4>,
    /// Values below the first or above the second look up to exactly zero (see
    /// [`Self::clear_bounds`]).
    clear: (f32, f32),
}

impl StepTable {
    fn new(points: &[(f32, [f32; 4])], ratio: f32, premultiply: bool) -> Self {
        let (lo, hi) = (points[0].0, points[points.len() - 1].0);
        let narrowest = points
            .windows(2)
            .map(|w| w[1].0 - w[0].0)
            .filter(|&g| g > 0.0)
            .fold(f32::INFINITY, f32::min);
        let span = hi - lo;
        // A function of one point (or none of positive width) is constant: two equal entries.
        let n = if span > 0.0 && narrowest.is_finite() {
            ((span / narrowest * STEP_TABLE_PER_PIECE).ceil() as usize + 1).clamp(1024, LUT_SIZE)
        } else {
            2
        };
        let axis = Axis::new(lo, hi, n);
        let lut = (0..n)
            .map(|k| {
                let c = interpolate(points, axis.value(k));
                if c[3] <= 0.0 {
                    return glam::Vec4::ZERO;
                }
                let a = 1.0 - (1.0 - c[3]).powf(ratio);
                let m = if premultiply { a } else { 1.0 };
                glam::Vec4::new(c[0] * m, c[1] * m, c[2] * m, a)
            })
            .collect::<Vec<_>>();
        let clear = Self::clear_of(axis, &lut);
        StepTable { axis, lut, clear }
    }

    /// The bounds of [`Self::clear_bounds`] for `lut`: the interpolated lookup of a value
    /// reads two neighbouring entries, so every value whose bracket lies within the leading
    /// (trailing) run of zero entries gives zero. The bounds stay one entry inside those runs,
    /// which covers the rounding of the value-to-entry conversion many times over.
    fn clear_of(axis: Axis, lut: &[glam::Vec4]) -> (f32, f32) {
        let zero = |c: &&glam::Vec4| **c == glam::Vec4::ZERO;
        let (lead, trail) = (
            lut.iter().take_while(zero).count(),
            lut.iter().rev().take_while(zero).count(),
        );
        let n = lut.len();
        let below = if lead >= 3 && lead < n {
            axis.value(lead - 2)
        } else {
            f32::NEG_INFINITY
        };
        let above = if trail >= 3 && trail < n {
            axis.value(n - trail + 1)
        } else {
            f32::INFINITY
        };
        (below, above)
    }

    /// `(below, above)`: every value `v < below` or `v > above` looks up to exactly zero
    /// (`-inf` and `inf` when the table has no such run), so a chunk of such values adds
    /// nothing and needs no lookup.
    #[inline]
    pub(crate) fn clear_bounds(&self) -> (f32, f32) {
        self.clear
    }

    /// The table's first value, entries per value unit, and entries (for the vector lookup).
    #[inline]
    pub(crate) fn layout(&self) -> (f32, f32, &[glam::Vec4]) {
        (self.axis.lo, self.axis.scale, &self.lut)
    }

    /// The entry of `v`, interpolated (NaN is transparent).
    #[inline(always)]
    pub(crate) fn lookup(&self, v: f32) -> [f32; 4] {
        if v.is_nan() {
            return [0.0; 4];
        }
        let (k, f) = self.axis.bracket(v);
        let (a, b) = (self.lut[k], self.lut[k + 1]);
        (a + (b - a) * f).to_array()
    }

    /// The skipping structure of this table: the largest opacity [`Self::lookup`] gives any
    /// value range (the maximum over the entries that bound it).
    pub(crate) fn alpha_range(&self) -> AlphaRange {
        AlphaRange::new_interpolated(self.axis, self.lut.iter().map(|c| c.w).collect())
    }
}

/// A piecewise-linear factor in `[0, 1]` over a non-negative quantity (gradient magnitude).
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    axis: Axis,
    lut: Vec<f32>,
}

impl Curve {
    /// From `(x, factor)` points in increasing `x`; the end factors hold beyond the ends.
    pub fn from_points(points: &[(f32, f32)]) -> Result<Self> {
        let pts: Vec<(f32, [f32; 1])> = points.iter().map(|&(x, y)| (x, [y])).collect();
        check_points(&pts, "gradient_opacity")?;
        for (_, y) in points {
            ensure_param!(
                y.is_finite() && (0.0..=1.0).contains(y),
                "gradient_opacity",
                "factors must be in [0, 1], got {y}"
            );
        }
        let axis = Axis::new(pts[0].0, pts[pts.len() - 1].0, 4096);
        let lut = (0..4096)
            .map(|k| interpolate(&pts, axis.value(k))[0])
            .collect();
        Ok(Curve { axis, lut })
    }

    /// The factor at `x`.
    #[inline]
    pub fn at(&self, x: f32) -> f32 {
        self.lut[self.axis.index(x)]
    }
}

/// One rectangle of a 2D transfer function: values in `value`, gradient magnitudes (value
/// units per world unit) in `gradient`, get colour and opacity `rgba`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Region2D {
    /// `[low, high]` value.
    pub value: [f32; 2],
    /// `[low, high]` gradient magnitude; the high end may be infinite.
    pub gradient: [f32; 2],
    /// Colour and opacity (per reference step).
    pub rgba: [f32; 4],
}

/// Colour and opacity over (value, gradient magnitude), from rectangles. Where rectangles
/// overlap, opacities combine as independent layers (`1 - prod(1 - a_i)`) and colours average
/// weighted by opacity.
#[derive(Debug, Clone, PartialEq)]
pub struct TransferFunction2D {
    value: Axis,
    gradient: Axis,
    table: Vec<[f32; 4]>,
}

impl TransferFunction2D {
    /// Build the table from `regions`.
    pub fn from_regions(regions: &[Region2D]) -> Result<Self> {
        ensure_param!(
            !regions.is_empty(),
            "transfer_function",
            "a 2D transfer function needs at least one region"
        );
        for r in regions {
            check_rgba(&r.rgba)?;
            ensure_param!(
                r.value.iter().all(|v| v.is_finite()) && r.value[0] <= r.value[1],
                "transfer_function",
                "a region's value range must be finite and increasing, got {:?}",
                r.value
            );
            ensure_param!(
                !r.gradient[0].is_nan()
                    && r.gradient[0].is_finite()
                    && r.gradient[0] >= 0.0
                    && r.gradient[0] <= r.gradient[1],
                "transfer_function",
                "a region's gradient range must be >= 0 and increasing, got {:?}",
                r.gradient
            );
        }
        let [nv, ng] = TABLE_2D;
        let v_lo = regions
            .iter()
            .map(|r| r.value[0])
            .fold(f32::INFINITY, f32::min);
        let v_hi = regions
            .iter()
            .map(|r| r.value[1])
            .fold(f32::NEG_INFINITY, f32::max);
        // One empty entry beyond each end, so values outside every region look up transparent.
        let pad = (v_hi - v_lo).max(f32::MIN_POSITIVE) / (nv - 3) as f32;
        let value = Axis::new(v_lo - pad, v_hi + pad, nv);
        // The last gradient entry lies above every finite bound: it stands for "steeper still".
        let g_top = regions
            .iter()
            .flat_map(|r| r.gradient)
            .filter(|g| g.is_finite())
            .fold(0.0f32, f32::max)
            .max(f32::MIN_POSITIVE)
            * 1.25;
        let gradient = Axis::new(0.0, g_top, ng);
        let mut table = vec![[0f32; 4]; nv * ng];
        for gi in 0..ng {
            let g = gradient.value(gi);
            for vi in 0..nv {
                let v = value.value(vi);
                let (mut clear, mut rgb, mut weight) = (1.0f32, [0f32; 3], 0f32);
                for r in regions {
                    let inside = (r.value[0]..=r.value[1]).contains(&v)
                        && g >= r.gradient[0]
                        && g <= r.gradient[1];
                    if inside {
                        clear *= 1.0 - r.rgba[3];
                        weight += r.rgba[3];
                        for c in 0..3 {
                            rgb[c] += r.rgba[3] * r.rgba[c];
                        }
                    }
                }
                if weight > 0.0 {
                    let e = &mut table[gi * nv + vi];
                    *e = [
                        rgb[0] / weight,
                        rgb[1] / weight,
                        rgb[2] / weight,
                        1.0 - clear,
                    ];
                }
            }
        }
        Ok(TransferFunction2D {
            value,
            gradient,
            table,
        })
    }

    /// RGBA at value `v` and gradient magnitude `g` (NaN is transparent).
    #[inline]
    pub fn lookup(&self, v: f32, g: f32) -> [f32; 4] {
        if v.is_nan() {
            return [0.0; 4];
        }
        let (vi, gi) = (self.value.index(v), self.gradient.index(g));
        self.table[gi * self.value.n + vi]
    }

    /// The skipping structure: the largest opacity over any value range, at any gradient.
    pub fn alpha_range(&self) -> AlphaRange {
        let nv = self.value.n;
        let alphas = (0..nv)
            .map(|vi| {
                (0..self.gradient.n)
                    .map(|gi| self.table[gi * nv + vi][3])
                    .fold(0.0, f32::max)
            })
            .collect();
        AlphaRange::new(self.value, alphas)
    }
}

/// The largest opacity of a table over any value range, in constant time (a sparse table of
/// maxima over power-of-two runs of entries).
pub struct AlphaRange {
    axis: Axis,
    levels: Vec<Vec<f32>>,
    /// The table is read by interpolation: a range reaches the entries on both sides of it.
    interpolated: bool,
}

impl AlphaRange {
    fn new_interpolated(axis: Axis, alphas: Vec<f32>) -> Self {
        AlphaRange {
            interpolated: true,
            ..Self::new(axis, alphas)
        }
    }

    fn new(axis: Axis, alphas: Vec<f32>) -> Self {
        let n = alphas.len();
        let mut levels = vec![alphas];
        let mut width = 1;
        while width * 2 <= n {
            let prev = &levels[levels.len() - 1];
            let next: Vec<f32> = (0..=n - 2 * width)
                .map(|k| prev[k].max(prev[k + width]))
                .collect();
            levels.push(next);
            width *= 2;
        }
        AlphaRange {
            axis,
            levels,
            interpolated: false,
        }
    }

    /// The largest opacity the table gives any value.
    pub fn peak(&self) -> f32 {
        self.levels[0].iter().fold(0.0, |m, &a| m.max(a))
    }

    /// The largest opacity the table gives any value in `[lo, hi]`.
    #[inline]
    pub fn max_alpha(&self, lo: f32, hi: f32) -> f32 {
        if lo > hi {
            return 0.0; // an empty range: a brick of NaNs only, which look up transparent
        }
        let (a, b) = if self.interpolated {
            // A fraction of one (a value at or past the last entry) reads the next entry only.
            let (a, f) = self.axis.bracket(lo);
            let a = if f >= 1.0 { a + 1 } else { a };
            let (b, f) = self.axis.bracket(hi);
            (a, if f > 0.0 { b + 1 } else { b })
        } else {
            (self.axis.index(lo), self.axis.index(hi))
        };
        let level = (usize::BITS - 1 - (b - a + 1).leading_zeros()) as usize;
        let row = &self.levels[level];
        row[a].max(row[b + 1 - (1 << level)])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alpha_range_matches_a_scan() {
        let tf = TransferFunction::from_points(&[
            (0.0, [0.0; 4]),
            (10.0, [0.0; 4]),
            (12.0, [1.0, 1.0, 1.0, 0.5]),
            (14.0, [0.0; 4]),
        ])
        .unwrap();
        let r = tf.alpha_range();
        for (lo, hi) in [
            (0.0, 9.9),
            (0.0, 10.5),
            (12.5, 20.0),
            (14.1, 20.0),
            (-5.0, 0.0),
        ] {
            let scan = (0..=1000)
                .map(|k| tf.lookup(lo + (hi - lo) * k as f32 / 1000.0)[3])
                .fold(0.0, f32::max);
            let got = r.max_alpha(lo, hi);
            assert!(got >= scan, "{lo}..{hi}: {got} < {scan}");
            assert_eq!(got == 0.0, scan == 0.0, "{lo}..{hi}");
        }
    }

    #[test]
    fn clear_bounds_enclose_only_values_that_look_up_to_zero() {
        // Zero opacity on [0, 70] and on [200, 255]: the bounds must sit within half a value
        // unit of those ends (so the chunks they clear are the transparent ones), and every
        // value beyond them must look up to exactly zero.
        let tf = TransferFunction::from_points(&[
            (0.0, [0.0; 4]),
            (70.0, [0.3, 0.3, 0.3, 0.0]),
            (90.0, [0.8, 0.5, 0.3, 0.3]),
            (180.0, [0.9, 0.8, 0.7, 0.6]),
            (200.0, [1.0, 1.0, 1.0, 0.0]),
            (255.0, [1.0, 1.0, 1.0, 0.0]),
        ])
        .unwrap();
        for (ratio, premultiply) in [(0.5, true), (0.5, false), (2.0, true)] {
            let table = tf.for_step(ratio, premultiply);
            let (below, above) = table.clear_bounds();
            assert!(below > 69.5 && below <= 70.0, "below {below}");
            assert!((200.0..200.5).contains(&above), "above {above}");
            let mut v = -20.0f32;
            while v < below {
                assert_eq!(table.lookup(v), [0.0; 4], "{v}");
                v += 0.0137;
            }
            let mut v = 300.0f32;
            while v > above {
                assert_eq!(table.lookup(v), [0.0; 4], "{v}");
                v -= 0.0137;
            }
            // The floats next to the bounds, on their clear side.
            assert_eq!(table.lookup(below.next_down()), [0.0; 4]);
            assert_eq!(table.lookup(above.next_up()), [0.0; 4]);
            // Just inside the visible piece the lookup is not zero.
            assert!(table.lookup(70.5)[3] > 0.0 && table.lookup(199.5)[3] > 0.0);
        }
        // No zero run at either end: nothing is cleared.
        let ramp = TransferFunction::from_points(&[(0.0, [1.0, 1.0, 1.0, 0.1]), (10.0, [1.0; 4])])
            .unwrap();
        assert_eq!(
            ramp.for_step(1.0, true).clear_bounds(),
            (f32::NEG_INFINITY, f32::INFINITY)
        );
    }

    #[test]
    fn regions_overlap_as_layers_and_outside_is_clear() {
        let r = |v: [f32; 2], g: [f32; 2], rgba| Region2D {
            value: v,
            gradient: g,
            rgba,
        };
        let tf = TransferFunction2D::from_regions(&[
            r([10.0, 20.0], [0.0, f32::INFINITY], [1.0, 0.0, 0.0, 0.5]),
            r([15.0, 30.0], [5.0, 10.0], [0.0, 0.0, 1.0, 0.5]),
        ])
        .unwrap();
        assert_eq!(tf.lookup(12.0, 100.0), [1.0, 0.0, 0.0, 0.5]);
        let both = tf.lookup(17.0, 7.0);
        assert!((both[3] - 0.75).abs() < 1e-6 && (both[0] - 0.5).abs() < 1e-6);
        assert_eq!(tf.lookup(25.0, 2.0)[3], 0.0);
        assert_eq!(tf.lookup(25.0, 11.0)[3], 0.0);
        assert_eq!(tf.lookup(5.0, 7.0)[3], 0.0);
        assert_eq!(tf.lookup(35.0, 7.0)[3], 0.0);
        assert_eq!(tf.alpha_range().max_alpha(0.0, 9.0), 0.0);
        assert!(tf.alpha_range().max_alpha(21.0, 22.0) > 0.0);
    }

    #[test]
    fn preintegrated_constant_segments_follow_beer_lambert() {
        let tf = TransferFunction::from_points(&[
            (0.0, [1.0, 0.5, 0.0, 0.2]),
            (100.0, [1.0, 0.5, 0.0, 0.2]),
        ])
        .unwrap();
        let p = PreIntegrated::new(&tf, 1.0, 0.5);
        let c = p.segment(10.0, 90.0);
        let want = 1.0 - 0.8f32.powf(0.5);
        assert!((c[3] - want).abs() < 1e-5, "{} vs {want}", c[3]);
        assert!((c[1] - 0.5 * c[3]).abs() < 1e-6);
    }

    #[test]
    fn preintegrated_sees_a_spike_between_two_clear_values() {
        // The ends are clear, the value passes a thin opaque band: the segment is not clear.
        let tf = TransferFunction::from_points(&[
            (0.0, [0.0; 4]),
            (49.0, [0.0; 4]),
            (50.0, [1.0, 1.0, 1.0, 0.9]),
            (51.0, [0.0; 4]),
            (100.0, [0.0; 4]),
        ])
        .unwrap();
        let p = PreIntegrated::new(&tf, 1.0, 1.0);
        assert_eq!(tf.lookup(20.0)[3], 0.0);
        assert_eq!(tf.lookup(80.0)[3], 0.0);
        assert!(p.segment(20.0, 80.0)[3] > 0.01);
        assert_eq!(p.segment(20.0, 30.0)[3], 0.0);
        // Beyond the function's ends the values continue: a segment from -100 to 200 passes
        // the band once, a third of the way along: mean extinction over 300 units.
        let spike = p.segment(20.0, 80.0)[3];
        let wide = p.segment(-100.0, 200.0)[3];
        let band = -(1.0f64 - 0.9).ln() * 1.0; // ~1 unit wide triangle of peak opacity 0.9
        assert!(wide > 0.0 && wide < spike, "{wide} {spike} {band}");
        assert_eq!(p.segment(150.0, 300.0)[3], 0.0);
    }

    #[test]
    fn bad_functions_are_named() {
        assert!(TransferFunction::from_points(&[(1.0, [0.0; 4]), (0.0, [0.0; 4])]).is_err());
        assert!(Curve::from_points(&[(0.0, 2.0)]).is_err());
        let bad = Region2D {
            value: [5.0, 1.0],
            gradient: [0.0, 1.0],
            rgba: [0.0; 4],
        };
        assert!(TransferFunction2D::from_regions(&[bad]).is_err());
    }
}
