//! The vector kernels against the scalar sampler, lane by lane, for every voxel type.

use super::*;
use crate::volume::Grid;

fn rnd(seed: &mut u64) -> f32 {
    *seed = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*seed >> 40) as f32 / (1u64 << 24) as f32
}

/// Every lane equals the scalar method to the bit, for each voxel type, on random rays
/// that run through the faces and the last voxels (where chunks are refused).
fn lanes_equal_scalar<T: Voxel>(make: impl Fn(u64) -> T) {
    if !crate::cpu::test_can_run("avx2", crate::cpu::has_avx2()) {
        return;
    }
    let dims = [9usize, 7, 6];
    let data: Vec<T> = (0..dims.iter().product::<usize>())
        .map(|i| make(i as u64))
        .collect();
    let g = Grid::new(&data, dims).unwrap();
    let mut seed = 7u64;
    let (mut vec_values, mut vec_diffs, mut partial_diffs, mut face_lanes) = (0, 0, 0, 0);
    let mut inside = 0;
    for offset in [[0usize; 3], [3, 2, 5]] {
        let s = Sampler::with_offset(&g, offset);
        for _ in 0..3000 {
            let a =
                [0, 1, 2].map(|k| offset[k] as f32 + rnd(&mut seed) * (dims[k] + 2) as f32 - 1.5);
            let delta = [0, 1, 2].map(|_| (rnd(&mut seed) - 0.5) * 0.8);
            let j0 = (rnd(&mut seed) * 4.0) as i64;
            let last = j0 + (rnd(&mut seed) * 9.0) as i64;
            let mut v = [f32::NAN; LANES];
            let mut d = [[f32::NAN; LANES]; 3];
            // SAFETY: AVX2 was checked above; the grid is tiny.
            let (ok_v, ok_d) = unsafe {
                (
                    s.trilinear8(a, delta, j0, last, &mut v),
                    s.central_difference8(a, delta, j0, last, &mut d),
                )
            };
            let ends = [0, 1, 2].map(|k| a[k] + j0 as f32 * delta[k]);
            let ends = [
                ends,
                [0, 1, 2].map(|k| a[k] + last.max(j0) as f32 * delta[k]),
            ];
            if s.segment_inside(ends, 1e-4) {
                let mut w = [f32::NAN; LANES];
                // SAFETY: as above; every lane lies between the two ends.
                unsafe { s.trilinear8_inside(a, delta, j0, last.max(j0), &mut w) };
                for (lane, &got) in w.iter().enumerate() {
                    let j = (j0 + lane as i64).min(last.max(j0)) as f32;
                    let p = [0, 1, 2].map(|k| a[k] + j * delta[k]);
                    assert_eq!(got.to_bits(), s.trilinear(p).to_bits(), "{p:?}");
                }
                inside += 1;
            }
            let mut apart = [[f32::NAN; LANES]; 3];
            // SAFETY: as above.
            let ok_apart = unsafe { s.central_difference_apart8(a, delta, j0, last, &mut apart) };
            for lane in 0..LANES {
                let j = (j0 + lane as i64).min(last) as f32;
                let p = [0, 1, 2].map(|k| a[k] + j * delta[k]);
                if ok_v {
                    assert_eq!(v[lane].to_bits(), s.trilinear(p).to_bits(), "{p:?}");
                }
                let q = [0, 1, 2].map(|k| p[k] - offset[k] as f32);
                let interior = (0..3).all(|k| q[k] >= 0.5 && q[k] < (dims[k] - 1) as f32 - 0.5);
                if ok_apart && !interior {
                    let want = s.central_difference(p);
                    for k in 0..3 {
                        assert_eq!(apart[k][lane].to_bits(), want[k].to_bits(), "{p:?} {k}");
                    }
                    face_lanes += 1;
                }
                if ok_d & (1 << lane) != 0 {
                    let want = s.central_difference(p);
                    for k in 0..3 {
                        assert_eq!(d[k][lane].to_bits(), want[k].to_bits(), "{p:?} {k}");
                    }
                }
            }
            vec_values += ok_v as usize;
            vec_diffs += (ok_d == 0xFF) as usize;
            partial_diffs += (ok_d != 0 && ok_d != 0xFF) as usize;
        }
    }
    // Most chunks take the vector path; some (near the end of the data) are refused,
    // except for f32, whose gathers read nothing beyond the voxel.
    assert!(vec_values > 4000, "{vec_values}");
    assert_eq!(vec_values < 6000, overread(T::KIND) > 0, "{vec_values}");
    assert!(vec_diffs > 100, "{vec_diffs}");
    // Chunks that cross a face keep their interior lanes.
    assert!(partial_diffs > 100, "{partial_diffs}");
    assert!(face_lanes > 1000, "{face_lanes}");
    // Some chunks lie a voxel or more inside and take the clamp-free kernel.
    assert!(inside > 50, "{inside}");
}

/// The deep-interior pair gives the values and central differences of the one-sample
/// methods to the bit, and refuses chunks with a lane too near a face (or not `u8`); so
/// does the clamp-free trilinear on segments found inside.
#[test]
fn deep_values_and_differences_equal_scalar() {
    if !crate::cpu::test_can_run("avx2", crate::cpu::has_avx2()) {
        return;
    }
    let dims = [20usize, 17, 15];
    let data: Vec<u8> = (0..dims.iter().product::<usize>())
        .map(|i| ((i * 37 + 11) % 251) as u8)
        .collect();
    let g = Grid::new(&data, dims).unwrap();
    let mut seed = 23u64;
    let (mut deep, mut refused, mut inside) = (0, 0, 0);
    for offset in [[0usize; 3], [3, 2, 5]] {
        let s = Sampler::with_offset(&g, offset);
        for _ in 0..4000 {
            let a =
                [0, 1, 2].map(|k| offset[k] as f32 + 0.5 + rnd(&mut seed) * (dims[k] - 1) as f32);
            let delta = [0, 1, 2].map(|_| (rnd(&mut seed) - 0.5) * 0.5);
            let last = (rnd(&mut seed) * 9.0) as i64;
            let mut v = [f32::NAN; LANES];
            // SAFETY: AVX2 was checked above; the grid is tiny.
            let Some(rows) = (unsafe { s.deep_values8(a, delta, 0, last, &mut v) }) else {
                refused += 1;
                continue;
            };
            // A chunk inside by the segment test takes the clamp-free values too.
            let ends = [a, [0, 1, 2].map(|k| a[k] + last as f32 * delta[k])];
            if s.segment_inside(ends, 1e-4) {
                let mut w = [f32::NAN; LANES];
                // SAFETY: as above; every lane lies between the two ends.
                unsafe { s.trilinear8_inside(a, delta, 0, last, &mut w) };
                assert_eq!(w.map(f32::to_bits), v.map(f32::to_bits));
                inside += 1;
            }
            let mut d = [[f32::NAN; LANES]; 3];
            // SAFETY: as above, on `deep_values8`'s rows.
            unsafe { s.deep_differences8(&rows, &mut d) };
            deep += 1;
            for lane in 0..LANES {
                let j = (lane as i64).min(last) as f32;
                let p = [0, 1, 2].map(|k| a[k] + j * delta[k]);
                let q = [0, 1, 2].map(|k| p[k] - offset[k] as f32);
                assert!((0..3).all(|k| q[k] >= 1.0 && q[k] < (dims[k] - 3) as f32 + 1.0));
                assert_eq!(v[lane].to_bits(), s.trilinear(p).to_bits(), "{p:?}");
                let want = s.central_difference(p);
                for k in 0..3 {
                    assert_eq!(d[k][lane].to_bits(), want[k].to_bits(), "{p:?} {k}");
                }
            }
        }
    }
    assert!(
        deep > 2000 && refused > 500 && inside > 1000,
        "{deep} {refused} {inside}"
    );
    // Other voxel types go the general way.
    let wide: Vec<u16> = data.iter().map(|&x| x as u16).collect();
    let gw = Grid::new(&wide, dims).unwrap();
    let mut v = [0f32; LANES];
    // SAFETY: as above.
    let none = unsafe { Sampler::new(&gw).deep_values8([9.0; 3], [0.1; 3], 0, 7, &mut v) };
    assert!(none.is_none());
}

/// The lanes `beyond8` returns are exactly those whose cell bound beats the holder.
fn beyond_matches_the_cell_bounds<T: Voxel>(make: impl Fn(u64) -> T) {
    if !crate::cpu::test_can_run("avx2", crate::cpu::has_avx2()) {
        return;
    }
    let dims = [9usize, 7, 6];
    let data: Vec<T> = (0..dims.iter().product::<usize>())
        .map(|i| make(i as u64))
        .collect();
    let g = Grid::new(&data, dims).unwrap();
    let s = Sampler::new(&g);
    let mut seed = 5u64;
    let mut seen = 0;
    for max in [true, false] {
        let cb = crate::minmax::CellBounds::build(&g, max).unwrap();
        for _ in 0..3000 {
            let a = [0, 1, 2].map(|k| rnd(&mut seed) * (dims[k] + 2) as f32 - 1.5);
            let delta = [0, 1, 2].map(|_| (rnd(&mut seed) - 0.5) * 0.8);
            let j0 = (rnd(&mut seed) * 4.0) as i64;
            let m = 1 + (rnd(&mut seed) * 8.0) as usize % LANES;
            let lane = (rnd(&mut seed) * 8.0) as usize % LANES;
            let j = (j0 + lane as i64).min(j0 + m as i64 - 1) as f32;
            let best = s.trilinear([0, 1, 2].map(|k| a[k] + j * delta[k]));
            let best_j = j0 + (rnd(&mut seed) * 10.0) as i64 - 1;
            let ray = (a, delta);
            // SAFETY: AVX2 was checked above; the grid is tiny.
            let got = unsafe {
                if max {
                    s.beyond8::<true>(&cb.values, cb.dims, ray, j0, m, best, best_j)
                } else {
                    s.beyond8::<false>(&cb.values, cb.dims, ray, j0, m, best, best_j)
                }
            };
            let Some(mask) = got else { continue };
            seen += 1;
            for lane in 0..LANES {
                let j = j0 + lane as i64;
                let want = lane < m && {
                    let p = [0, 1, 2].map(|k| a[k] + j as f32 * delta[k]);
                    let c = s.cell(p);
                    let bound = cb.values[(c[2] * cb.dims[1] + c[1]) * cb.dims[0] + c[0]].to_f32();
                    let strict = if max { bound > best } else { bound < best };
                    strict || (bound == best && j < best_j)
                };
                assert_eq!(mask >> lane & 1 == 1, want, "lane {lane} of {m}");
            }
        }
    }
    assert!(seen > 4000, "{seen}");
}

#[test]
fn beyond8_matches_the_cell_bounds() {
    beyond_matches_the_cell_bounds(|i| ((i * 37 + 11) % 251) as u8);
    beyond_matches_the_cell_bounds(|i| (((i * 7919 + 3) % 65521) as u16 as i16).wrapping_sub(3));
    beyond_matches_the_cell_bounds(|i| ((i * 37 % 101) as f32 - 50.0) * 0.37);
}

/// A grid one voxel wide in x has no x neighbour to pair with: the one-voxel gathers run,
/// and still equal the scalar method.
#[test]
fn single_column_grids_take_the_unpaired_gathers() {
    if !crate::cpu::test_can_run("avx2", crate::cpu::has_avx2()) {
        return;
    }
    let dims = [1usize, 9, 7];
    let data: Vec<u16> = (0..63).map(|i| (i * 7919 % 6553) as u16).collect();
    let g = Grid::new(&data, dims).unwrap();
    let s = Sampler::new(&g);
    let mut seed = 11u64;
    let mut taken = 0;
    for _ in 0..500 {
        let a = [0.0, rnd(&mut seed) * 6.0, rnd(&mut seed) * 4.0];
        let delta = [
            0.0,
            (rnd(&mut seed) - 0.5) * 0.6,
            (rnd(&mut seed) - 0.5) * 0.6,
        ];
        let mut v = [f32::NAN; LANES];
        // SAFETY: AVX2 was checked above; the grid is tiny.
        if unsafe { s.trilinear8(a, delta, 0, 7, &mut v) } {
            taken += 1;
            for (lane, &got) in v.iter().enumerate() {
                let p = [0, 1, 2].map(|k| a[k] + lane as f32 * delta[k]);
                assert_eq!(got.to_bits(), s.trilinear(p).to_bits(), "{p:?}");
            }
        }
    }
    assert!(taken > 100, "{taken}");
}

#[test]
fn u8_lanes_equal_scalar() {
    lanes_equal_scalar(|i| ((i * 37 + 11) % 251) as u8);
}

#[test]
fn u16_lanes_equal_scalar() {
    lanes_equal_scalar(|i| ((i * 7919 + 3) % 65521) as u16);
}

#[test]
fn i16_lanes_equal_scalar() {
    lanes_equal_scalar(|i| (((i * 7919 + 3) % 65521) as u16 as i16).wrapping_sub(3));
}

#[test]
fn f32_lanes_equal_scalar() {
    lanes_equal_scalar(|i| ((i * 37 % 101) as f32 - 50.0) * 0.37);
}
