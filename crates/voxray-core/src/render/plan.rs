//! The render plan: what a render decides before its first ray, in one place.
//!
//! `Choices::decide` settles the step, which kept structures the render uses or builds
//! (skipping blocks, cell bounds, the padded copy), the kernel level and the traversal (the
//! ray-order walk or block footprints), from the volume, the camera, the settings and the
//! [`Exec`](crate::Exec) options; what it chose can be asked for ([`choices`]) by tests and
//! benchmarks, and every choice can be forced through `Exec`, so that both sides of each fast
//! path are compared in one process. `project` and `shade` then build the structures, the
//! mode family's integrator and the driver's pass, and run it.

use std::ops::Deref;

use crate::camera::{Camera, ResolvedCamera};
use crate::cancel::Cancel;
use crate::error::{ensure_limit, ensure_param, Result};
use crate::exec::Traversal;
use crate::minmax::CellBounds;
use crate::prepared::{BlockLevels, Prepared, PAD};
use crate::render::composite::{Brick, GlobalGrid, Partial};
use crate::render::driver::{drive, ColorFilm, Pass, ProjectionFilm, Skip};
use crate::render::integrate::dvr::DvrIntegrator;
use crate::render::integrate::extreme::Extreme;
use crate::render::integrate::field::Field;
use crate::render::integrate::iso::Iso;
use crate::render::integrate::line::Line;
use crate::render::lighting::Lights;
use crate::render::look::{validate_look, Look, RgbaImage};
use crate::render::span::Setup;
use crate::render::traversal::footprint::{Footprints, Layout};
use crate::render::traversal::Blocks;
use crate::render::{Mode, RenderSettings, TILE};
use crate::sampling::{Interpolation, Sampler};
use crate::volume::{AnyVolume, Voxel, VoxelKind};
use crate::with_volume;

/// What a render draws, by mode family.
#[derive(Debug, Clone, Copy)]
pub enum Family<'l> {
    /// A projection (X-ray, MIP, MinIP, average).
    Projection(Mode),
    /// A colour render.
    Color(&'l Look),
}

/// What a render chose before its first ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choices {
    /// The sample distance, world units.
    pub step: f64,
    /// The render reads skipping blocks (min/max per 8^3 voxels, and coarse ones).
    pub blocks: bool,
    /// Its structures come from (and stay in) the volume's [`Prepared`].
    pub kept: bool,
    /// MIP and MinIP read each trilinear cell's corner bound.
    pub cell_bounds: bool,
    /// DVR samples an edge-padded copy of the volume.
    pub padded: bool,
    /// The traversal: [`Traversal::Walk`] or [`Traversal::Footprints`].
    pub traversal: Traversal,
    /// Samples may go through the AVX2 kernels (the CPU has them and `Exec` allows them).
    pub vector: bool,
}

impl Choices {
    /// The choices for `brick` of `global` (kept structures in `prepared`, when given) seen by
    /// `camera`.
    pub(crate) fn decide<T: Voxel>(
        brick: &Brick<'_, T>,
        global: &GlobalGrid,
        camera: &ResolvedCamera,
        settings: &RenderSettings,
        family: Family<'_>,
        prepared: Option<&Prepared>,
    ) -> Result<Self> {
        let exec = &settings.exec;
        let step = settings.resolve_step(global)?;
        let blocks = settings.skipping
            && match family {
                Family::Color(Look::Dvr(d)) => !d.back_to_front,
                _ => true,
            };
        let extreme = matches!(family, Family::Projection(Mode::Mip | Mode::Minip));
        let dvr = matches!(family, Family::Color(Look::Dvr(_)));
        let cell_bounds = blocks && extreme && settings.interpolation == Interpolation::Trilinear;
        let padded = dvr
            && exec.padded
            && prepared.is_some()
            && T::KIND == VoxelKind::U8
            && brick.offset == [0; 3]
            && Prepared::pads(brick.grid.dims());
        // Footprints for parallel rays where the family has a pass over them.
        let has_footprints = blocks && !camera.perspective && (extreme || dvr);
        let traversal = match exec.traversal {
            Traversal::Walk => Traversal::Walk,
            Traversal::Auto | Traversal::Footprints if has_footprints => Traversal::Footprints,
            _ => Traversal::Walk,
        };
        let vector = settings.interpolation == Interpolation::Trilinear && exec.kernels.avx2();
        // The work asked for, bounded before any: every pixel's ray at most the volume's
        // diagonal long (the step's own check bounds a ray).
        let corners = global.geometry.box_corners(global.dims);
        let per_ray = ((corners[0] - corners[7]).length() / step).ceil() + 1.0;
        let samples = (camera.width * camera.height) as f64 * per_ray;
        ensure_limit!(
            samples <= settings.max_samples,
            "the render would take up to {samples:.3e} samples ({} x {} pixels, up to {per_ray:.0} \
             samples a ray), above the limit of {:.3e}: raise max_samples (--max-samples), or use \
             a larger step or a smaller image",
            camera.width,
            camera.height,
            settings.max_samples
        );
        Ok(Choices {
            step,
            blocks,
            kept: prepared.is_some(),
            cell_bounds,
            padded,
            traversal,
            vector,
        })
    }
}

/// What a render of `volume` by `camera` and `settings` (drawing `look`, or the projection
/// `settings.mode` when `None`) would choose; nothing is rendered or built.
pub fn choices(
    volume: &AnyVolume<'_>,
    camera: &Camera,
    settings: &RenderSettings,
    look: Option<&Look>,
) -> Result<Choices> {
    settings.validate()?;
    let global = GlobalGrid {
        dims: volume.dims(),
        geometry: *volume.geometry(),
    };
    let rc = camera.resolve(&global.geometry.box_corners(global.dims))?;
    let family = look.map_or(Family::Projection(settings.mode), Family::Color);
    with_volume!(volume, v => Choices::decide(
        &Brick::whole(v.grid), &global, &rc, settings, family, v.prepared
    ))
}

/// A structure borrowed from a [`Prepared`] or built for this render alone.
enum Kept<'p, X> {
    Borrowed(&'p X),
    Owned(X),
}

impl<X> Deref for Kept<'_, X> {
    type Target = X;
    fn deref(&self) -> &X {
        match self {
            Kept::Borrowed(x) => x,
            Kept::Owned(x) => x,
        }
    }
}

/// The skipping blocks of `brick`: kept in `prepared` when given, else built now.
fn blocks_of<'p, T: Voxel>(
    brick: &Brick<'_, T>,
    prepared: Option<&'p Prepared>,
) -> Result<Kept<'p, BlockLevels>> {
    Ok(match prepared {
        Some(p) => Kept::Borrowed(p.blocks(&brick.grid)?),
        None => Kept::Owned(BlockLevels::build(&brick.grid)),
    })
}

/// Render `brick` of `global` into a projection's partial image (`prepared`: the brick's kept
/// structures; it is then the whole volume).
pub(crate) fn project<T: Voxel>(
    brick: &Brick<'_, T>,
    global: &GlobalGrid,
    camera: &ResolvedCamera,
    settings: &RenderSettings,
    prepared: Option<&Prepared>,
    cancel: Option<&Cancel>,
) -> Result<Partial> {
    let family = Family::Projection(settings.mode);
    let choices = Choices::decide(brick, global, camera, settings, family, prepared)?;
    let step = choices.step;
    settings.exec.run(|| -> Result<Partial> {
        let setup = Setup::for_brick(global, brick.lo, brick.hi, step, &settings.clipping, camera);
        let levels = choices
            .blocks
            .then(|| blocks_of(brick, prepared))
            .transpose()?;
        let max = settings.mode == Mode::Mip;
        let cells = match (choices.cell_bounds, prepared) {
            (false, _) => None,
            (true, Some(p)) => Some(Kept::Borrowed(p.cell_bounds(&brick.grid, max)?)),
            (true, None) => Some(Kept::Owned(CellBounds::build(&brick.grid, max)?)),
        };
        let sampler = Sampler::with_offset(&brick.grid, brick.offset);
        let blocks = levels.as_deref().map(|l| Blocks {
            sampler: &sampler,
            fine: &l.fine,
            coarse: &l.coarse,
        });
        let vector = sampler.vector_kernels(settings.interpolation, settings.exec.kernels);
        let footprints = match (choices.traversal, &levels) {
            (Traversal::Footprints, Some(l)) => {
                let layout = layout(&l.fine, brick, global, camera);
                Some(if max {
                    Footprints::extremes::<true>(&layout, camera)
                } else {
                    Footprints::extremes::<false>(&layout, camera)
                })
            }
            _ => None,
        };
        let pass = Pass {
            setup: &setup,
            camera,
            jitter: settings.jitter_seed,
            far: None,
            skip: footprints.as_ref().map_or(Skip::Nothing, Skip::Tiles),
            offset: sampler.offset(),
            vector,
            cancel,
        };
        let interpolation = settings.interpolation;
        let cells = cells.as_deref();
        let film: ProjectionFilm = match settings.mode {
            Mode::Xray | Mode::Average => {
                let line = Line {
                    sampler: &sampler,
                    interpolation,
                    vector,
                    blocks,
                };
                drive(&line, &pass)?
            }
            Mode::Mip => {
                let e = Extreme::<T, true>::new(&sampler, interpolation, vector, blocks, cells);
                drive(&e, &pass)?
            }
            Mode::Minip => {
                let e = Extreme::<T, false>::new(&sampler, interpolation, vector, blocks, cells);
                drive(&e, &pass)?
            }
        };
        let want_depth = settings.depth && matches!(settings.mode, Mode::Mip | Mode::Minip);
        Ok(Partial {
            mode: settings.mode,
            camera: *camera,
            step,
            value: film.value,
            depth: want_depth.then_some(film.depth),
            chord: film.chord,
        })
    })?
}

/// Where footprints are drawn: the fine blocks of `brick` and the image's tiles.
fn layout<'g, T>(
    fine: &'g crate::minmax::MinMaxGrid,
    brick: &Brick<'_, T>,
    global: &'g GlobalGrid,
    camera: &ResolvedCamera,
) -> Layout<'g> {
    Layout {
        mm: fine,
        offset: brick.offset,
        global_dims: global.dims,
        geometry: &global.geometry,
        tile: TILE,
        tiles: [camera.width.div_ceil(TILE), camera.height.div_ceil(TILE)],
    }
}

/// Render `brick` of `global` in colour, each ray stopping at `far[pixel]` when given
/// (`prepared`: the brick's kept structures; it is then the whole volume).
#[allow(clippy::too_many_arguments)]
pub(crate) fn shade<T: Voxel>(
    brick: &Brick<'_, T>,
    global: &GlobalGrid,
    camera: &ResolvedCamera,
    settings: &RenderSettings,
    look: &Look,
    far: Option<&[f32]>,
    prepared: Option<&Prepared>,
    cancel: Option<&Cancel>,
) -> Result<RgbaImage> {
    validate_look(look)?;
    if let Some(far) = far {
        ensure_param!(
            far.len() == camera.width * camera.height,
            "depth",
            "has {} values for a {}x{} image",
            far.len(),
            camera.width,
            camera.height
        );
    }
    let choices = Choices::decide(
        brick,
        global,
        camera,
        settings,
        Family::Color(look),
        prepared,
    )?;
    let step = choices.step;
    settings.exec.run(|| -> Result<RgbaImage> {
        let geometry = &global.geometry;
        let grid = &brick.grid;
        let setup = Setup::for_brick(global, brick.lo, brick.hi, step, &settings.clipping, camera);
        let sampler = Sampler::with_offset(grid, brick.offset);
        // DVR may read the padded copy (see `prepared::Padded`): no chunk near a face takes
        // the clamped kernels. The walk and the footprints keep the grid's sampler.
        let padded = match (choices.padded, prepared) {
            (true, Some(p)) => p.padded(grid)?,
            _ => None,
        };
        let padded_sampler = padded.as_ref().map(|g| Sampler::padded(g, PAD));
        let field_sampler = padded_sampler.as_ref().unwrap_or(&sampler);
        let field = Field::new(field_sampler, settings.interpolation, geometry);
        let levels = choices
            .blocks
            .then(|| blocks_of(brick, prepared))
            .transpose()?;
        let blocks = levels.as_deref().map(|l| Blocks {
            sampler: &sampler,
            fine: &l.fine,
            coarse: &l.coarse,
        });
        let vector = field_sampler.vector_kernels(settings.interpolation, settings.exec.kernels);
        let mut pass = Pass {
            setup: &setup,
            camera,
            jitter: settings.jitter_seed,
            far,
            skip: Skip::Nothing,
            offset: sampler.offset(),
            // The first hits' eight-ray test needs AVX2 only.
            vector: settings.exec.kernels.avx2(),
            cancel,
        };
        let film: ColorFilm = match look {
            Look::Dvr(dvr) => {
                let integrator =
                    DvrIntegrator::new(dvr, &field, blocks, step, camera.forward, vector);
                // Under parallel rays, DVR rays start at their first visible block.
                let first_hits = match (choices.traversal, &levels, integrator.visible_fine()) {
                    (Traversal::Footprints, Some(l), Some(visible)) => {
                        let layout = layout(&l.fine, brick, global, camera);
                        Some(Footprints::visible(&layout, camera, |id| visible[id]))
                    }
                    _ => None,
                };
                if let Some(fp) = &first_hits {
                    pass.skip = Skip::FirstHits(fp);
                }
                drive(&integrator, &pass)?
            }
            Look::Iso {
                level,
                color,
                lighting,
            } => {
                let iso = Iso {
                    field: &field,
                    blocks,
                    level: *level,
                    color: *color,
                    lights: Lights::new(lighting, camera.forward),
                    setup: &setup,
                };
                drive(&iso, &pass)?
            }
        };
        Ok(RgbaImage {
            rgba: film.rgba,
            depth: film.depth,
            camera: *camera,
        })
    })?
}
