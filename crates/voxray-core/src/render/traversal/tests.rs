//! The block walk against a block-by-block reference, its runs, stops and pieces, and the
//! eight-ray test against the one-ray one.

use super::*;
use crate::minmax::COARSE_SHIFT;
use crate::ray::intersect_box_inv;
use crate::volume::Grid;

fn rnd(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*seed >> 11) as f64 / (1u64 << 53) as f64
}

/// A ray through the box of `dims` with samples every `step`, as the tile loop sets it up.
fn span_through(dims: [usize; 3], seed: &mut u64) -> Option<Span> {
    let o = [0, 1, 2].map(|k| rnd(seed) * dims[k] as f64 * 1.4 - 0.2 * dims[k] as f64);
    let mut d = [0, 1, 2].map(|_| rnd(seed) - 0.5);
    // Some rays run parallel to an axis or two.
    if rnd(seed) < 0.2 {
        d[(rnd(seed) * 3.0) as usize % 3] = 0.0;
    }
    if rnd(seed) < 0.1 {
        d = [0.0, 0.0, 1.0];
    }
    // Some barely move along an axis (a near-axial view of a rotated grid).
    if rnd(seed) < 0.15 {
        d[(rnd(seed) * 3.0) as usize % 3] = (rnd(seed) - 0.5) * 1e-6;
    }
    let len = d.iter().map(|x| x * x).sum::<f64>().sqrt();
    if len == 0.0 {
        return None;
    }
    let d = d.map(|x| x / len);
    let inv = d.map(|x| if x == 0.0 { 0.0 } else { 1.0 / x });
    let hi = dims.map(|n| n as f64 - 0.5);
    let (t_in, t_out) =
        intersect_box_inv(o, d, inv, [-0.5; 3], hi, f64::NEG_INFINITY, f64::INFINITY)?;
    let step = 0.2 + rnd(seed) * 0.7;
    let n = ((t_out - t_in) / step).floor() as i64;
    if n < 2 {
        return None;
    }
    let t0 = t_in + 0.5 * step;
    let a = [0, 1, 2].map(|k| (o[k] + d[k] * t0) as f32);
    let delta = [0, 1, 2].map(|k| (d[k] * step) as f32);
    let reach = (0..3)
        .map(|i| a[i].abs().max((a[i] + n as f32 * delta[i]).abs()))
        .fold(1.0, f32::max);
    let j0 = (rnd(seed) * n as f64 * 0.3) as i64;
    Some(Span {
        a,
        delta,
        j0,
        j1: n,
        n,
        t0,
        step,
        t_in,
        t_out,
        margin: 8.0 * f32::EPSILON * reach,
    })
}

/// The walk in runs visits exactly the samples of the block-by-block walk, and with them
/// every sample whose cell lies in a kept block (of a kept coarse block); runs come in
/// order and do not overlap.
#[test]
fn runs_visit_what_the_brick_walk_visits() {
    let dims = [45usize, 37, 29];
    let data: Vec<u8> = (0..dims.iter().product::<usize>())
        .map(|i| (i * 7 % 13) as u8)
        .collect();
    let grid = Grid::new(&data, dims).unwrap();
    let sampler = Sampler::new(&grid);
    let fine = MinMaxGrid::build(&grid);
    let coarse = fine.coarsen(COARSE_SHIFT);
    let ctx = Blocks {
        sampler: &sampler,
        fine: &fine,
        coarse: &coarse,
    };
    let mut seed = 17u64;
    let (mut rays, mut visited) = (0, 0usize);
    for trial in 0..3000 {
        // Keep sets from all to none.
        let p = (trial % 5) as f64 / 4.0;
        let kept_fine: Vec<bool> = (0..fine.ranges.len()).map(|_| rnd(&mut seed) < p).collect();
        let kept_coarse: Vec<bool> = (0..coarse.ranges.len())
            .map(|_| rnd(&mut seed) < 0.5 + p / 2.0)
            .collect();
        let keep = |b: BlockRef| match b.level {
            Level::Fine => kept_fine[b.id],
            Level::Coarse => kept_coarse[b.id],
        };
        let Some(span) = span_through(dims, &mut seed) else {
            continue;
        };
        rays += 1;
        let mut by_block = vec![false; span.n as usize];
        ctx.walk(
            &span,
            |b, _| keep(b),
            |j, end| (j..end).for_each(|k| by_block[k as usize] = true),
            |_| true,
        );
        let mut in_runs = vec![false; span.n as usize];
        let mut last_end = span.j0;
        // Horizons from none to endless: long runs come in pieces, or whole.
        let horizons = [0, 40, i64::MAX];
        let mut h = trial / 5 % 3;
        let stopped = ctx.walk_runs(&span, keep, horizons[h], |j, end| {
            assert!(
                j >= last_end && end > j && end <= span.j1,
                "{j} {end} {last_end}"
            );
            last_end = end;
            (j..end).for_each(|k| in_runs[k as usize] = true);
            h = (h + 1) % 3;
            ControlFlow::Continue(horizons[h])
        });
        assert!(!stopped);
        assert_eq!(by_block, in_runs, "{span:?}");
        for k in span.j0..span.j1 {
            let c = sampler.cell(span.pos(k));
            let f = c.map(|x| x >> fine.shift);
            let g = c.map(|x| x >> coarse.shift);
            let fid = (f[2] * fine.blocks[1] + f[1]) * fine.blocks[0] + f[0];
            let gid = (g[2] * coarse.blocks[1] + g[1]) * coarse.blocks[0] + g[0];
            if kept_fine[fid] && kept_coarse[gid] {
                assert!(in_runs[k as usize], "sample {k} of {span:?}");
            }
        }
        visited += in_runs.iter().filter(|&&v| v).count();
    }
    assert!(rays > 1500 && visited > 10000, "{rays} {visited}");
}

/// A ray that barely moves along x (as near-axial views of a rotated grid give) crosses the
/// faces of the other axes as sharply as any ray: the runs kept for one block hold that
/// block's samples and a few more, not the whole ray, and a block beside the ray holds none.
#[test]
fn nearly_axial_rays_keep_their_runs_tight() {
    let dims = [64usize, 64, 64];
    let mut data = vec![0u8; dims.iter().product()];
    // One hot block at block coordinates (3, 3, 3): voxels 24..32 on each axis.
    for z in 24..32 {
        for y in 24..32 {
            for x in 24..32 {
                data[(z * 64 + y) * 64 + x] = 200;
            }
        }
    }
    let grid = Grid::new(&data, dims).unwrap();
    let sampler = Sampler::new(&grid);
    let fine = MinMaxGrid::build(&grid);
    let coarse = fine.coarsen(COARSE_SHIFT);
    let ctx = Blocks {
        sampler: &sampler,
        fine: &fine,
        coarse: &coarse,
    };
    let step = 0.25f32;
    for slope in [1e-9f32, 1e-7, 1e-5] {
        let a = [27.3f32, 28.6, -0.4];
        let delta = [slope * step, 0.0, step];
        let n = (64.0 / step) as i64;
        let span = Span {
            a,
            delta,
            j0: 0,
            j1: n,
            n,
            t0: 0.0,
            step: step as f64,
            t_in: 0.0,
            t_out: 64.0,
            margin: 8.0 * f32::EPSILON * 64.0,
        };
        let mut visited = 0;
        ctx.walk_runs(
            &span,
            |b| b.range.1 > 0.0,
            i64::MAX,
            |j, end| {
                visited += end - j;
                ControlFlow::Continue(i64::MAX)
            },
        );
        // Kept: the hot block and the one before it along z, whose last cells have corners
        // in it (16 voxels, 64 samples); the whole ray is 256.
        assert!(
            visited <= (17.0 / step) as i64,
            "slope {slope}: {visited} samples"
        );
        assert!(
            visited >= (8.0 / step) as i64,
            "slope {slope}: {visited} samples"
        );
        let walk = Walk::new(&span, [0.0; 3]);
        let (ja, jb) = walk.samples_in(&span, [24.0; 3], [32.0; 3]);
        assert!(
            jb - ja <= (9.0 / step) as i64 && jb > ja,
            "slope {slope}: {ja}..{jb}"
        );
        let (ja, jb) = walk.samples_in(&span, [32.0, 24.0, 24.0], [40.0, 32.0, 32.0]);
        assert!(
            ja >= jb,
            "slope {slope}: a block beside the ray holds {ja}..{jb}"
        );
    }
}

/// A visit that returns true ends the walk there.
#[test]
fn a_visit_can_stop_the_runs() {
    let dims = [30usize, 30, 30];
    let data = vec![1u8; 27000];
    let grid = Grid::new(&data, dims).unwrap();
    let sampler = Sampler::new(&grid);
    let fine = MinMaxGrid::build(&grid);
    let coarse = fine.coarsen(COARSE_SHIFT);
    let ctx = Blocks {
        sampler: &sampler,
        fine: &fine,
        coarse: &coarse,
    };
    // Fine blocks kept as the black squares of a 3D chessboard: a run per block.
    let nb = fine.blocks;
    let keep = |b: BlockRef| {
        let (x, y, z) = (b.id % nb[0], b.id / nb[0] % nb[1], b.id / (nb[0] * nb[1]));
        b.level == Level::Coarse || (x + y + z) % 2 == 0
    };
    let mut seed = 5u64;
    let span = loop {
        if let Some(s) = span_through(dims, &mut seed) {
            let mut runs = 0;
            ctx.walk_runs(&s, keep, i64::MAX, |_, _| {
                runs += 1;
                ControlFlow::Continue(i64::MAX)
            });
            if runs > 2 {
                break s;
            }
        }
    };
    let mut calls = 0;
    let stopped = ctx.walk_runs(&span, keep, i64::MAX, |_, _| {
        calls += 1;
        ControlFlow::Break(())
    });
    assert!(stopped && calls == 1);
}

/// A visitor that may stop soon gets a long run of kept blocks in pieces of whole
/// quanta, in order and together the run; one that cannot gets it whole.
#[test]
fn long_runs_come_in_pieces_within_the_horizon() {
    let dims = [64usize, 64, 64];
    let data = vec![1u8; 64 * 64 * 64];
    let grid = Grid::new(&data, dims).unwrap();
    let sampler = Sampler::new(&grid);
    let fine = MinMaxGrid::build(&grid);
    let coarse = fine.coarsen(COARSE_SHIFT);
    let ctx = Blocks {
        sampler: &sampler,
        fine: &fine,
        coarse: &coarse,
    };
    let mut seed = 9u64;
    let mut split = 0;
    for _ in 0..200 {
        let Some(span) = span_through(dims, &mut seed) else {
            continue;
        };
        for horizon in [0, i64::MAX] {
            let mut pieces = Vec::new();
            let stopped = ctx.walk_runs(
                &span,
                |_| true,
                horizon,
                |j, end| {
                    pieces.push((j, end));
                    ControlFlow::Continue(horizon)
                },
            );
            assert!(!stopped);
            if span.j1 <= span.j0 {
                assert!(pieces.is_empty());
                continue;
            }
            assert_eq!(pieces[0].0, span.j0);
            assert_eq!(pieces[pieces.len() - 1].1, span.j1);
            for w in pieces.windows(2) {
                assert_eq!(w[0].1, w[1].0, "{pieces:?}");
                assert_eq!((w[0].1 - w[0].0) % RUN_QUANTUM, 0, "{pieces:?}");
            }
            if horizon == i64::MAX {
                assert_eq!(pieces.len(), 1);
            } else {
                // No piece runs more than a block's samples past the quantum it needed.
                let longest = pieces.iter().map(|p| p.1 - p.0).max().unwrap();
                let block = (8.0 * 3f64.sqrt() / span.step).ceil() as i64;
                assert!(longest <= MIN_RUN + block + RUN_QUANTUM, "{pieces:?}");
                split += (pieces.len() > 1) as usize;
            }
        }
    }
    assert!(split > 50, "{split}");
}

/// Eight parallel rays at a time find the runs the one-ray test finds, lane by lane:
/// random rays (some along axes), shifted copies sharing `delta`, random boxes.
#[cfg(all(target_arch = "x86_64", feature = "simd"))]
#[test]
fn eight_walks_at_once_equal_one_by_one() {
    if !crate::cpu::test_can_run("avx2", crate::cpu::has_avx2()) {
        return;
    }
    let dims = [23usize, 17, 12];
    let mut seed = 5u64;
    let (mut rays, mut hits) = (0, 0);
    for _ in 0..400 {
        let Some(base) = span_through(dims, &mut seed) else {
            continue;
        };
        // Eleven rays: lanes past the last (and a missing ray) hold zeros.
        let spans: Vec<Option<Span>> = (0..11)
            .map(|k| {
                (k != 4).then(|| {
                    let mut s = base;
                    for a in 0..3 {
                        s.a[a] += (rnd(&mut seed) * 6.0 - 3.0) as f32;
                    }
                    s.j0 = (rnd(&mut seed) * s.n as f64 * 0.5) as i64;
                    s.j1 = s.j0 + (rnd(&mut seed) * (s.n - s.j0) as f64) as i64;
                    s
                })
            })
            .collect();
        let offset = [1.0, 0.0, 2.0];
        let walks: Vec<Option<Walk>> = spans
            .iter()
            .map(|s| s.as_ref().map(|s| Walk::new(s, offset)))
            .collect();
        let lanes = Walks::new(&spans, &walks, true).expect("parallel rays");
        for _ in 0..20 {
            // Boxes about a sample of the base ray: the shifted rays hit some, miss some.
            let p = base.pos((rnd(&mut seed) * base.n as f64) as i64);
            let lo = [0, 1, 2].map(|k| p[k] - offset[k] - (rnd(&mut seed) * 5.0) as f32);
            let hi = [0, 1, 2].map(|k| lo[k] + (rnd(&mut seed) * 9.0) as f32);
            for i in [0, 8] {
                // SAFETY: AVX2 was checked; lanes up to 16 lie within 11 rays plus eight.
                let (mask, first) = unsafe { lanes.samples_in8(i, lo, hi) };
                for l in 0..8 {
                    let Some(Some(span)) = spans.get(i + l) else {
                        continue;
                    };
                    let walk = walks[i + l].as_ref().unwrap();
                    let (ja, jb) = walk.samples_in(span, lo, hi);
                    rays += 1;
                    assert_eq!(mask >> l & 1 == 1, ja < jb, "{span:?} {lo:?} {hi:?}");
                    if ja < jb {
                        hits += 1;
                        assert_eq!(first[l] as i64, ja, "{span:?} {lo:?} {hi:?}");
                    }
                }
            }
        }
    }
    assert!(hits > 2000 && rays - hits > 2000, "{hits} of {rays}");
}
