//! Renders of one volume started at the same time from several threads, each the first to
//! need the volume's kept structures: they must all finish, with the pictures of renders run
//! one at a time.

#![allow(clippy::needless_range_loop)]

use std::sync::mpsc;
use std::time::Duration;

use voxray_core::{
    render, render_rgba, AnyVolume, Camera, Dvr, Exec, Geometry, Grid, Lighting, Look, Mode,
    Prepared, RenderSettings, TransferFunction, Volume,
};

/// What one render asks for: a projection mode or a colour look.
#[derive(Clone, Copy, Debug)]
enum Job {
    Projection(Mode),
    Dvr,
    Iso,
}

const JOBS: [Job; 6] = [
    Job::Projection(Mode::Mip),
    Job::Projection(Mode::Minip),
    Job::Projection(Mode::Xray),
    Job::Projection(Mode::Average),
    Job::Dvr,
    Job::Iso,
];

/// A field with structure (a ball over a ramp) so that skipping has bricks to skip and keep.
fn field(n: usize) -> Vec<u16> {
    let c = n as f64 / 2.0;
    let mut out = Vec::with_capacity(n * n * n);
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let r = ((i as f64 - c).powi(2) + (j as f64 - c).powi(2) + (k as f64 - c).powi(2))
                    .sqrt();
                let ball = if r < c * 0.6 { 3000.0 } else { 0.0 };
                out.push((ball + 10.0 * i as f64) as u16);
            }
        }
    }
    out
}

fn run(
    job: Job,
    data: &[u16],
    n: usize,
    prepared: Option<&Prepared>,
    threads: Option<usize>,
) -> Vec<f32> {
    let grid = Grid::new(data, [n, n, n]).unwrap();
    let mut volume = Volume::new(grid, Geometry::default());
    if let Some(p) = prepared {
        volume = volume.with_prepared(p);
    }
    let volume = AnyVolume::U16(volume);
    let camera = Camera::orbit(30.0, 20.0, 48, 48);
    let settings = RenderSettings {
        mode: match job {
            Job::Projection(m) => m,
            _ => Mode::Xray,
        },
        exec: Exec {
            threads,
            ..Default::default()
        },
        ..Default::default()
    };
    match job {
        Job::Projection(_) => render(&volume, &camera, &settings).unwrap().values,
        Job::Dvr => {
            let tf = TransferFunction::from_points(&[
                (0.0, [1.0, 1.0, 1.0, 0.0]),
                (3000.0, [1.0, 0.5, 0.2, 0.8]),
            ])
            .unwrap();
            let look = Look::Dvr(Dvr {
                lighting: Some(Lighting::default()),
                ..Dvr::new(tf, 1.0)
            });
            render_rgba(&volume, &camera, &settings, &look)
                .unwrap()
                .rgba
        }
        Job::Iso => {
            let look = Look::Iso {
                level: 1500.0,
                color: [1.0, 1.0, 1.0],
                lighting: Lighting::default(),
            };
            render_rgba(&volume, &camera, &settings, &look)
                .unwrap()
                .rgba
        }
    }
}

/// Every pair of jobs (a job with itself too), each pair on a fresh `Prepared`, started at once
/// from two threads sharing the default pool and, separately, a pool of two. A deadlock shows
/// as a pair that has not finished within the timeout.
#[test]
fn first_renders_at_once_of_every_mode_pair_finish_with_the_serial_pictures() {
    let n = 72;
    let data: &'static [u16] = Box::leak(field(n).into_boxed_slice());
    let alone: Vec<Vec<f32>> = JOBS
        .iter()
        .map(|&j| run(j, data, n, Some(&Prepared::new()), Some(1)))
        .collect();
    for threads in [None, Some(2)] {
        for round in 0..3 {
            for a in 0..JOBS.len() {
                for b in a..JOBS.len() {
                    let prepared: &'static Prepared = Box::leak(Box::new(Prepared::new()));
                    let (tx, rx) = mpsc::channel();
                    for (slot, job) in [(a, JOBS[a]), (b, JOBS[b])] {
                        let tx = tx.clone();
                        std::thread::spawn(move || {
                            let _ = tx.send((slot, run(job, data, n, Some(prepared), threads)));
                        });
                    }
                    for _ in 0..2 {
                        let (slot, pixels) = rx.recv_timeout(Duration::from_secs(60)).unwrap_or_else(|_| {
                            panic!(
                                "{:?} and {:?} (threads {threads:?}, round {round}) did not finish: deadlock",
                                JOBS[a], JOBS[b]
                            )
                        });
                        assert_eq!(
                            pixels, alone[slot],
                            "{:?} alongside another render",
                            JOBS[slot]
                        );
                    }
                }
            }
        }
    }
}
