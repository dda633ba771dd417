//! The floor grid over the tracking area, with every cell's region in every camera,
//! projected once when the grid is built.

use glam::DVec2;
use rayon::prelude::*;

use super::DetectParams;
use crate::geometry::PersonBox;
use crate::occlusion::{self, Region, Span};
use crate::rig::Rig;

pub(super) struct Cell {
    pub(super) position_m: DVec2,
    pub(super) regions: Vec<Option<Region>>,
    /// Per camera, the pixels the region's bands share (they may overlap by a row at their
    /// boundaries): the bands' foreground is at most their span's plus this.
    pub(super) overlap_px: Vec<u32>,
}

/// The floor grid over the tracking area, with every cell's region per camera.
pub struct DetectionGrid {
    pub origin_m: DVec2,
    pub cols: usize,
    pub rows: usize,
    pub cell_m: f64,
    /// Row-major, `rows x cols`; `None` for cells outside the tracking area.
    pub(super) cells: Vec<Option<Cell>>,
    /// The coarse grid of a coarse-to-fine scan (see [`DetectParams::coarse_above_cells`]).
    pub(super) coarse: Option<Box<DetectionGrid>>,
}

impl DetectionGrid {
    /// The cells of `rig`'s tracking area at `cell_m` (a float: a huge area would overflow
    /// any integer count).
    pub fn cell_count(rig: &Rig, cell_m: f64) -> f64 {
        let (min, max) = rig.area().bounds_m();
        let side = |extent: f64| (extent / cell_m).ceil().max(1.0);
        side(max.x - min.x) * side(max.y - min.y)
    }

    pub fn new(rig: &Rig, shape: &PersonBox, cell_m: f64) -> DetectionGrid {
        let (min, max) = rig.area().bounds_m();
        let cols = (((max.x - min.x) / cell_m).ceil() as usize).max(1);
        let rows = (((max.y - min.y) / cell_m).ceil() as usize).max(1);
        let cells: Vec<Option<Cell>> = (0..rows * cols)
            .into_par_iter()
            .map(|i| {
                let position_m =
                    min + DVec2::new((i % cols) as f64 + 0.5, (i / cols) as f64 + 0.5) * cell_m;
                rig.area().contains(position_m).then(|| {
                    let regions: Vec<Option<Region>> = rig
                        .cameras()
                        .iter()
                        .map(|c| occlusion::region(c, shape, position_m.extend(0.0)))
                        .collect();
                    let overlap_px = regions
                        .iter()
                        .map(|r| r.as_ref().map_or(0, band_overlap_px))
                        .collect();
                    Cell {
                        position_m,
                        regions,
                        overlap_px,
                    }
                })
            })
            .collect();
        DetectionGrid {
            origin_m: min,
            cols,
            rows,
            cell_m,
            cells,
            coarse: None,
        }
    }

    /// The grid `params` ask for: at `params.cell_m`, with a coarse grid at twice the cell
    /// size where it has more than `params.coarse_above_cells` cells.
    pub fn for_params(rig: &Rig, shape: &PersonBox, params: &DetectParams) -> DetectionGrid {
        let mut grid = DetectionGrid::new(rig, shape, params.cell_m);
        if (grid.cols * grid.rows) as u64 > params.coarse_above_cells {
            grid.coarse = Some(Box::new(DetectionGrid::new(
                rig,
                shape,
                2.0 * params.cell_m,
            )));
        }
        grid
    }

    /// Whether the scan goes coarse to fine.
    pub fn is_coarse_to_fine(&self) -> bool {
        self.coarse.is_some()
    }
}

/// The pixels that a region's bands count twice or more: their total area less the area
/// of their union.
pub(super) fn band_overlap_px(region: &Region) -> u32 {
    let union: u64 = occlusion::union_by_rows(&region.bands)
        .iter()
        .map(Span::area_px)
        .sum();
    (region.area_px() - union) as u32
}
