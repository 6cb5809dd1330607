//! Resampling a grid to another spacing by trilinear interpolation, in parallel.
//!
//! The new grid covers the same box: along each axis `n' = max(1, round(n s / s'))` voxels of
//! spacing `s'`, the first centre half a new voxel inside the box face. Directions are kept, so
//! each axis maps on its own: new centre `i'` lies at old index `-0.5 + (i' + 0.5) s' / s`.

use rayon::prelude::*;

use crate::error::{ensure_param, Error, Result};
use crate::exec::Exec;
use crate::sampling::Sampler;
use crate::volume::{Geometry, Grid, Voxel};

/// A resampled grid: values (x fastest), dims and geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct Resampled {
    /// `nx * ny * nz` trilinear values.
    pub values: Vec<f32>,
    /// `[nx, ny, nz]`.
    pub dims: [usize; 3],
    /// The new grid's placement.
    pub geometry: Geometry,
}

/// The dims of `grid` resampled from `geometry`'s spacing to `spacing` (x, y, z).
pub fn resampled_dims(
    dims: [usize; 3],
    geometry: &Geometry,
    spacing: [f64; 3],
) -> Result<[usize; 3]> {
    for (name, s) in ["spacing x", "spacing y", "spacing z"].iter().zip(spacing) {
        ensure_param!(
            s.is_finite() && s > 0.0,
            "spacing",
            "{name} must be finite and positive, got {s}"
        );
    }
    let mut out = [0usize; 3];
    for a in 0..3 {
        let n = (dims[a] as f64 * geometry.spacing[a] / spacing[a])
            .round()
            .max(1.0);
        if n > crate::volume::MAX_AXIS_VOXELS as f64 {
            return Err(Error::Limit(format!(
                "resampling to spacing {} along axis {a} would make {n} voxels",
                spacing[a]
            )));
        }
        out[a] = n as usize;
    }
    Ok(out)
}

/// Resample `grid` placed by `geometry` to voxels of `spacing` (x, y, z) over the same box.
/// `max_voxels` bounds the new grid; `exec` as for rendering.
pub fn resample<T: Voxel>(
    grid: &Grid<'_, T>,
    geometry: &Geometry,
    spacing: [f64; 3],
    max_voxels: usize,
    exec: &Exec,
) -> Result<Resampled> {
    let dims = resampled_dims(grid.dims(), geometry, spacing)?;
    let count = dims[0] * dims[1] * dims[2];
    if count > max_voxels {
        return Err(Error::Limit(format!(
            "resampling would make {}x{}x{} = {count} voxels, above the limit of {max_voxels}",
            dims[0], dims[1], dims[2]
        )));
    }
    // Old index of each new centre, per axis.
    let coords: Vec<Vec<f32>> = (0..3)
        .map(|a| {
            let r = spacing[a] / geometry.spacing[a];
            (0..dims[a])
                .map(|i| (-0.5 + (i as f64 + 0.5) * r) as f32)
                .collect()
        })
        .collect();
    let sampler = Sampler::new(grid);
    let mut values = vec![0f32; count];
    let plane = dims[0] * dims[1];
    let fill = |values: &mut [f32]| {
        values
            .par_chunks_mut(plane)
            .enumerate()
            .for_each(|(k, out)| {
                let z = coords[2][k];
                for (j, row) in out.chunks_mut(dims[0]).enumerate() {
                    let y = coords[1][j];
                    for (i, v) in row.iter_mut().enumerate() {
                        *v = sampler.trilinear([coords[0][i], y, z]);
                    }
                }
            })
    };
    exec.run(|| fill(&mut values))?;
    let lin = geometry.index_to_world_linear();
    let shift =
        glam::DVec3::from_array([0, 1, 2].map(|a| -0.5 + 0.5 * spacing[a] / geometry.spacing[a]));
    let origin = (glam::DVec3::from_array(geometry.origin) + lin * shift).to_array();
    let geometry = Geometry::new(spacing, origin, geometry.direction)?;
    Ok(Resampled {
        values,
        dims,
        geometry,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_fields_resample_exactly_and_the_box_is_kept() {
        let d = [6usize, 5, 4];
        let g = Geometry::new(
            [1.0, 2.0, 3.0],
            [1.0, 1.0, 1.0],
            Geometry::default().direction,
        )
        .unwrap();
        let f = |x: f64, y: f64, z: f64| (2.0 * x - y + 0.5 * z) as f32;
        let mut data = Vec::new();
        for k in 0..d[2] {
            for j in 0..d[1] {
                for i in 0..d[0] {
                    let w = g.index_to_world(glam::DVec3::new(i as f64, j as f64, k as f64));
                    data.push(f(w.x, w.y, w.z));
                }
            }
        }
        let grid = Grid::new(&data, d).unwrap();
        let r = resample(&grid, &g, [0.5, 1.0, 1.5], usize::MAX, &Exec::threads(2)).unwrap();
        assert_eq!(r.dims, [12, 10, 8]);
        // Same box: the first new centre is a quarter of an old voxel inside the old first centre.
        let lo_old = g.index_to_world(glam::DVec3::splat(-0.5));
        let lo_new = r.geometry.index_to_world(glam::DVec3::splat(-0.5));
        assert!((lo_old - lo_new).length() < 1e-12);
        // Away from the clamped border the linear field is reproduced.
        for k in 2..6 {
            for j in 2..8 {
                for i in 2..10 {
                    let w = r
                        .geometry
                        .index_to_world(glam::DVec3::new(i as f64, j as f64, k as f64));
                    let got = r.values[(k * 10 + j) * 12 + i];
                    assert!((got - f(w.x, w.y, w.z)).abs() < 1e-4, "{i} {j} {k}");
                }
            }
        }
        let e = resample(&grid, &g, [0.0, 1.0, 1.0], usize::MAX, &Exec::default()).unwrap_err();
        assert!(e.to_string().contains("`spacing`"));
        let e = resample(&grid, &g, [0.01, 0.01, 0.01], 1000, &Exec::default()).unwrap_err();
        assert!(e.to_string().contains("above the limit"));
    }
}
