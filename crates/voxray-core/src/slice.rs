//! Planar slices through a volume: any orientation, nearest or trilinear, optionally a thick
//! slab reduced by maximum, minimum or mean (the thick-slab MIP of angiography reading).
//!
//! A [`Plane`] is seen looking along its normal: pixel `(row, col)` has its centre at
//! `centre + (col + 0.5 - W / 2) * pixel_u * right - (row + 0.5 - H / 2) * pixel_v * up`,
//! with `up` the given up vector made orthogonal to the normal and `right = normal x up`
//! (the camera convention, so an axial slice with normal +z and up -y shows x to the right and
//! y downward). Points outside the volume's box take `fill`; inside, sampling clamps to edge.

use glam::{DMat3, DVec3};
use rayon::prelude::*;

use crate::error::{ensure_param, Result};
use crate::exec::Exec;
#[cfg(all(target_arch = "x86_64", feature = "simd"))]
use crate::sampling::avx2;
use crate::sampling::{Interpolation, Sampler};
use crate::volume::{Geometry, Grid, Voxel};

/// How a thick slab is reduced along the normal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlabMode {
    /// Maximum (thick-slab MIP).
    Max,
    /// Minimum.
    Min,
    /// Mean.
    Mean,
}

/// A slice plane and its image grid, world coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// World point at the image centre.
    pub centre: [f64; 3],
    /// Viewing direction (normal to the plane).
    pub normal: [f64; 3],
    /// A world direction shown upward (made orthogonal to the normal).
    pub up: [f64; 3],
    /// Pixel size along the image's columns and rows, world units.
    pub pixel: [f64; 2],
    /// Image width and height in pixels.
    pub size: [usize; 2],
}

/// A thick slab: total thickness (world units), reduction and sample step along the normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slab {
    /// Thickness, centred on the plane.
    pub thickness: f64,
    /// Reduction along the normal.
    pub mode: SlabMode,
    /// Distance between samples along the normal; `None` is half the smallest spacing.
    pub step: Option<f64>,
}

impl Plane {
    /// Right and up unit vectors of the image, or an error naming what is degenerate.
    pub fn frame(&self) -> Result<(DVec3, DVec3, DVec3)> {
        let n = DVec3::from_array(self.normal);
        let up = DVec3::from_array(self.up);
        ensure_param!(
            n.is_finite() && n.length() > 1e-12,
            "normal",
            "must be a finite non-zero vector"
        );
        ensure_param!(up.is_finite(), "up", "must be finite");
        let n = n.normalize();
        let up = up - n * up.dot(n);
        ensure_param!(
            up.length() > 1e-9,
            "up",
            "must not be zero or parallel to the normal"
        );
        let up = up.normalize();
        Ok((n.cross(up), up, n))
    }
}

/// Sample `grid` on `plane` (and through `slab` when given); row-major `H x W` values.
pub fn slice<T: Voxel>(
    grid: &Grid<'_, T>,
    geometry: &Geometry,
    plane: &Plane,
    interpolation: Interpolation,
    slab: Option<Slab>,
    fill: f32,
    exec: &Exec,
) -> Result<Vec<f32>> {
    let (right, up, normal) = plane.frame()?;
    ensure_param!(
        DVec3::from_array(plane.centre).is_finite(),
        "point",
        "must be finite, got {:?}",
        plane.centre
    );
    for p in plane.pixel {
        ensure_param!(
            p.is_finite() && p > 0.0,
            "pixel_size",
            "must be finite and positive, got {p}"
        );
    }
    let [w, h] = plane.size;
    for (name, n) in [("width", w), ("height", h)] {
        ensure_param!(
            (1..=crate::camera::MAX_IMAGE_SIDE).contains(&n),
            name,
            "must be 1 to 16384 pixels, got {n}"
        );
    }
    ensure_param!(
        w * h <= crate::camera::MAX_IMAGE_PIXELS,
        "size",
        "{w}x{h} is {} pixels, above the limit of {}",
        w * h,
        crate::camera::MAX_IMAGE_PIXELS
    );
    let offsets: Vec<f64> = match slab {
        None => vec![0.0],
        Some(s) => {
            ensure_param!(
                s.thickness.is_finite() && s.thickness >= 0.0,
                "thickness",
                "must be >= 0, got {}",
                s.thickness
            );
            let step = s.step.unwrap_or(0.5 * geometry.min_spacing());
            ensure_param!(
                step.is_finite() && step > 0.0,
                "step",
                "must be finite and positive, got {step}"
            );
            let n = (s.thickness / step).floor() as i64;
            ensure_param!(
                n <= 100_000,
                "thickness",
                "{} over step {step} makes too many samples",
                s.thickness
            );
            (0..=n)
                .map(|k| (k as f64 - n as f64 / 2.0) * step)
                .collect()
        }
    };
    let mode = slab.map(|s| s.mode);
    let to_index = geometry.index_to_world_linear().inverse();
    let origin = DVec3::from_array(geometry.origin);
    let dims = grid.dims();
    let hi = DVec3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64) - 0.5;
    let sampler = Sampler::new(grid);
    let centre = DVec3::from_array(plane.centre);
    let pixel_world = |row: usize, col: usize| {
        centre + right * ((col as f64 + 0.5 - w as f64 / 2.0) * plane.pixel[0])
            - up * ((row as f64 + 0.5 - h as f64 / 2.0) * plane.pixel[1])
    };
    // Thin slices: the index position of a pixel, affine in the column (the same formula
    // on both paths, so they sample the same points).
    let col_step = to_index * (right * plane.pixel[0]);
    let row_start = |row: usize| {
        to_index * (centre - up * ((row as f64 + 0.5 - h as f64 / 2.0) * plane.pixel[1]) - origin)
    };
    let index_at =
        |start: DVec3, col: usize| start + col_step * (col as f64 + 0.5 - w as f64 / 2.0);
    let sample_at = |p: DVec3, m: &DMat3| -> Option<f32> {
        let q = *m * (p - origin);
        if q.cmplt(DVec3::splat(-0.5)).any() || q.cmpgt(hi).any() {
            return None;
        }
        Some(sampler.sample(q.as_vec3().to_array(), interpolation))
    };
    let mut out = vec![fill; w * h];
    let thin = offsets.len() == 1 && offsets[0] == 0.0;
    let vector = thin && sampler.vector_kernels(interpolation, exec.kernels);
    let rows = |out: &mut [f32]| {
        out.par_chunks_mut(w).enumerate().for_each(|(row, line)| {
            let start = row_start(row);
            #[cfg(all(target_arch = "x86_64", feature = "simd"))]
            if vector {
                // Eight pixels at once; positions as the scalar path computes them (in f64, then
                // rounded), values through the vector kernel, which equals the scalar sample.
                for (chunk, cols) in line.chunks_mut(avx2::LANES).enumerate() {
                    let mut q = [[0f32; avx2::LANES]; 3];
                    let mut inside = [false; avx2::LANES];
                    for lane in 0..cols.len() {
                        let p = index_at(start, chunk * avx2::LANES + lane);
                        inside[lane] = !(p.cmplt(DVec3::splat(-0.5)).any() || p.cmpgt(hi).any());
                        let p = p.as_vec3();
                        (q[0][lane], q[1][lane], q[2][lane]) = (p.x, p.y, p.z);
                    }
                    if !inside.contains(&true) {
                        continue;
                    }
                    for lane in cols.len()..avx2::LANES {
                        (q[0][lane], q[1][lane], q[2][lane]) = (q[0][0], q[1][0], q[2][0]);
                    }
                    let mut values = [0f32; avx2::LANES];
                    // SAFETY: `vector` holds only where the kernels run on this grid.
                    if !unsafe { sampler.trilinear_at8(&q, &mut values) } {
                        for (lane, v) in values.iter_mut().enumerate().take(cols.len()) {
                            *v = sampler.trilinear([q[0][lane], q[1][lane], q[2][lane]]);
                        }
                    }
                    for (lane, v) in cols.iter_mut().enumerate() {
                        if inside[lane] {
                            *v = values[lane];
                        }
                    }
                }
                return;
            }
            if thin {
                for (col, v) in line.iter_mut().enumerate() {
                    let q = index_at(start, col);
                    if !(q.cmplt(DVec3::splat(-0.5)).any() || q.cmpgt(hi).any()) {
                        *v = sampler.sample(q.as_vec3().to_array(), interpolation);
                    }
                }
                return;
            }
            for (col, v) in line.iter_mut().enumerate() {
                let p = pixel_world(row, col);
                let mut acc: Option<f64> = None;
                let mut count = 0usize;
                for &o in &offsets {
                    if let Some(x) = sample_at(p + normal * o, &to_index) {
                        let x = x as f64;
                        count += 1;
                        acc = Some(match (acc, mode) {
                            (None, _) => x,
                            (Some(a), Some(SlabMode::Max)) => a.max(x),
                            (Some(a), Some(SlabMode::Min)) => a.min(x),
                            (Some(a), _) => a + x,
                        });
                    }
                }
                if let Some(a) = acc {
                    *v = if mode == Some(SlabMode::Mean) {
                        (a / count as f64) as f32
                    } else {
                        a as f32
                    };
                }
            }
        })
    };
    exec.run(|| rows(&mut out))?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axial_slice_through_centres_is_the_array_slice() {
        let d = [5usize, 4, 3];
        let data: Vec<f32> = (0..60).map(|v| v as f32).collect();
        let g = Geometry::default();
        let grid = Grid::new(&data, d).unwrap();
        let plane = Plane {
            centre: [2.0, 1.5, 1.0],
            normal: [0.0, 0.0, 1.0],
            up: [0.0, -1.0, 0.0],
            pixel: [1.0, 1.0],
            size: [5, 4],
        };
        let s = slice(
            &grid,
            &g,
            &plane,
            Interpolation::Nearest,
            None,
            f32::NAN,
            &Exec::default(),
        )
        .unwrap();
        assert_eq!(s, data[20..40].to_vec());
        let slab = Slab {
            thickness: 2.0,
            mode: SlabMode::Max,
            step: Some(1.0),
        };
        let s = slice(
            &grid,
            &g,
            &plane,
            Interpolation::Nearest,
            Some(slab),
            f32::NAN,
            &Exec::default(),
        )
        .unwrap();
        assert_eq!(s, data[40..60].to_vec());
        let bad = Plane {
            up: [0.0, 0.0, 2.0],
            ..plane
        };
        assert!(slice(
            &grid,
            &g,
            &bad,
            Interpolation::Nearest,
            None,
            0.0,
            &Exec::default()
        )
        .unwrap_err()
        .to_string()
        .contains("`up`"));
    }
}
