//! Pre-integration: the colour and opacity of a whole ray segment between two values.

use super::{Axis, TransferFunction, LUT_SIZE, PREINTEGRATION_BINS};

/// Opacity per reference step to extinction per world unit; full opacity is capped just
/// below one so the extinction stays finite.
fn extinction(alpha: f32, reference_step: f64) -> f64 {
    -(1.0 - (alpha as f64).min(1.0 - 1e-6)).ln() / reference_step
}

/// Premultiplied colour and opacity of ray segments of one length between two values.
///
/// Kept as running integrals over the value of the extinction and of colour times extinction
/// (the "integral function" form of pre-integration): a segment's mean extinction is the
/// difference of two integrals over the difference of its end values. Beyond the transfer
/// function's ends it is constant, so the integrals continue as straight lines: any value
/// range is exact, with nothing to know about the volume in advance.
#[derive(Debug, Clone, PartialEq)]
pub struct PreIntegrated {
    axis: Axis,
    /// Running integral of the extinction, per value unit, at each entry.
    tau: Vec<f64>,
    /// Running integral of colour x extinction.
    color: Vec<[f64; 3]>,
    /// Extinction and colour at each entry.
    at: Vec<(f64, [f64; 3])>,
    length: f64,
}

impl PreIntegrated {
    /// The integrals of `tf` for segments of world length `length`, opacities given per
    /// `reference_step`.
    ///
    /// The segment's opacity is `1 - exp(-length * mean extinction)` with the extinction
    /// averaged over the values between the two ends; its colour is the extinction-weighted
    /// mean colour (self-attenuation inside one segment is neglected, as is usual).
    pub fn new(tf: &TransferFunction, reference_step: f64, length: f64) -> Self {
        let n = PREINTEGRATION_BINS;
        let (lo, hi) = tf.span();
        // The function read from its control points at the nearest of `LUT_SIZE` even steps
        // over its span, a grid finer than the bins (whose last step ends the bins): the
        // integrals do not depend on the resolution of the render tables.
        let fine = Axis::new(lo, hi, LUT_SIZE);
        let axis = Axis::new(fine.lo, fine.value(LUT_SIZE - 1), n);
        let at: Vec<(f64, [f64; 3])> = (0..n)
            .map(|k| {
                let c = tf.lookup_on_grid(axis.value(k));
                (
                    extinction(c[3], reference_step),
                    [c[0] as f64, c[1] as f64, c[2] as f64],
                )
            })
            .collect();
        let width = 1.0 / axis.scale as f64; // value units per entry
        let mut tau = vec![0f64; n];
        let mut color = vec![[0f64; 3]; n];
        for k in 1..n {
            let (a, b) = (at[k - 1], at[k]);
            tau[k] = tau[k - 1] + 0.5 * (a.0 + b.0) * width;
            for c in 0..3 {
                color[k][c] = color[k - 1][c] + 0.5 * (a.0 * a.1[c] + b.0 * b.1[c]) * width;
            }
        }
        PreIntegrated {
            axis,
            tau,
            color,
            at,
            length,
        }
    }

    /// The running integrals at value `v`, continued linearly beyond the ends.
    #[inline]
    fn integrals(&self, v: f32) -> (f64, [f64; 3]) {
        let x = ((v - self.axis.lo) * self.axis.scale) as f64;
        let last = self.axis.n - 1;
        let width = 1.0 / self.axis.scale as f64;
        let line = |k: usize, dx: f64| {
            let (t, c) = self.at[k];
            (
                self.tau[k] + t * dx * width,
                [0, 1, 2].map(|i| self.color[k][i] + t * c[i] * dx * width),
            )
        };
        if x <= 0.0 {
            return line(0, x);
        }
        if x >= last as f64 {
            return line(last, x - last as f64);
        }
        let k = x as usize;
        let f = x - k as f64;
        let mix = |a: f64, b: f64| a + (b - a) * f;
        (
            mix(self.tau[k], self.tau[k + 1]),
            [0, 1, 2].map(|i| mix(self.color[k][i], self.color[k + 1][i])),
        )
    }

    /// Premultiplied RGBA of a segment from value `front` to value `back` (NaN: transparent).
    #[inline]
    pub fn segment(&self, front: f32, back: f32) -> [f32; 4] {
        if front.is_nan() || back.is_nan() {
            return [0.0; 4];
        }
        let dv = (back - front) as f64;
        let (mean, col) = if (dv * self.axis.scale as f64).abs() < 1e-3 {
            // Ends within a thousandth of an entry: the value at the middle.
            let (t, c) = self.at[self.axis.index(0.5 * (front + back))];
            (t, c)
        } else {
            let (t0, c0) = self.integrals(front);
            let (t1, c1) = self.integrals(back);
            let dt = t1 - t0;
            let mean = dt / dv;
            let col = if dt.abs() > 0.0 {
                [0, 1, 2].map(|i| (c1[i] - c0[i]) / dt)
            } else {
                [0.0; 3]
            };
            (mean, col)
        };
        if mean <= 0.0 {
            return [0.0; 4];
        }
        let alpha = 1.0 - (-mean * self.length).exp();
        [
            (col[0] * alpha) as f32,
            (col[1] * alpha) as f32,
            (col[2] * alpha) as f32,
            alpha as f32,
        ]
    }
}
