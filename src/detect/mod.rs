//! Online target detection: a scan of the tracking area on a floor grid with the person
//! box. At each cell, the occupancy in a camera is the foreground fraction of the box's
//! region there, read from the integral image of the foreground mask (four lookups per
//! cell and camera). A cell is a detection where the occupancy is at least
//! [`DetectParams::min_occupancy`] in every camera in which the cell is unoccluded by the
//! targets already tracked, and it is unoccluded in at least [`DetectParams::min_cameras`].
//! Cells near existing targets are skipped; detections are thinned by non-maximum
//! suppression and refined to the occupancy-weighted centre of their passing neighbours.
//!
//! The regions of every cell in every camera are static, so they are projected once, when
//! the grid is built, not per frame.

mod cover;
mod grid;
mod params;
mod peaks;
mod scan;

pub use cover::{Exclusive, Known, exclusive_foreground};
pub use grid::DetectionGrid;
pub use params::{DEFAULT_MAX_CELLS, DetectParams};
pub use scan::{
    Detection, OCCUPANCY_NEAR_TARGET, OCCUPANCY_OUTSIDE, OCCUPANCY_TOO_FEW_CAMERAS, OccupancyMap,
    occupancy, top_occupancy,
};

#[cfg(test)]
mod tests {
    use super::cover::{cover, unexplained_occupancy};
    use super::*;
    use crate::geometry::PersonBox;
    use crate::occlusion::{self, Region, Span};
    use crate::segment::Segmentation;
    use crate::segment::{self, LABEL_BACKGROUND};
    use glam::DVec2;

    /// A `w x h` segmentation whose foreground is the columns `fg` (all rows).
    fn columns(w: u32, h: u32, fg: std::ops::Range<u32>) -> Segmentation {
        let mut seg = Segmentation {
            width_px: w,
            height_px: h,
            labels: (0..w * h)
                .map(|i| {
                    if fg.contains(&(i % w)) {
                        0
                    } else {
                        LABEL_BACKGROUND
                    }
                })
                .collect(),
            ..Segmentation::default()
        };
        segment::integrate(&mut seg);
        seg
    }

    fn region(u0: u32, u1: u32, h: u32) -> Region {
        let band = |k: u32| Span {
            u0,
            u1,
            v0: h - (k + 1) * h / 4,
            v1: h - k * h / 4,
        };
        Region {
            span: Span {
                u0,
                u1,
                v0: 0,
                v1: h,
            },
            bands: [band(0), band(1), band(2), band(3)],
            depth_m: 5.0,
        }
    }

    #[test]
    fn grown_grows_both_sides_and_clamps_at_the_left_edge() {
        let band = Span {
            u0: 10,
            u1: 30,
            v0: 4,
            v1: 8,
        };
        assert_eq!(
            band.grown(0.5, 0.0),
            Span {
                u0: 0,
                u1: 40,
                v0: 4,
                v1: 8
            }
        );
        assert_eq!(
            band.grown(0.25, 0.0),
            Span {
                u0: 5,
                u1: 35,
                v0: 4,
                v1: 8
            }
        );
        assert_eq!(band.grown(0.0, 0.0), band);
        assert_eq!(band.grown(-1.0, 0.0), band);
        assert_eq!(band.grown(f64::NAN, 0.0), band);
    }

    /// People painted as their boxes' regions in every hall16 camera: the coarse-to-fine
    /// scan finds each of them where the full scan does, and nothing else.
    #[test]
    fn coarse_to_fine_finds_what_the_full_scan_finds() {
        let rig = crate::synth::hall16_rig();
        let shape = PersonBox::default();
        let people = [
            DVec2::new(-7.3, 4.45),
            DVec2::new(0.12, 0.07),
            DVec2::new(1.0, 0.2),
            DVec2::new(6.66, -8.9),
            DVec2::new(-9.5, -9.5),
            DVec2::new(3.3, 7.77),
        ];
        let segmentations: Vec<Option<Segmentation>> = rig
            .cameras()
            .iter()
            .map(|camera| {
                let (w, h) = (camera.width_px(), camera.height_px());
                let mut labels = vec![LABEL_BACKGROUND; (w * h) as usize];
                for p in &people {
                    if let Some(region) = occlusion::region(camera, &shape, p.extend(0.0)) {
                        for b in &region.bands {
                            for v in b.v0..b.v1 {
                                for u in b.u0..b.u1 {
                                    labels[(v * w + u) as usize] = 0;
                                }
                            }
                        }
                    }
                }
                let mut seg = Segmentation {
                    width_px: w,
                    height_px: h,
                    labels,
                    ..Segmentation::default()
                };
                segment::integrate(&mut seg);
                Some(seg)
            })
            .collect();
        let params = DetectParams::default();
        let full = DetectionGrid::new(&rig, &shape, params.cell_m);
        let fine = DetectionGrid::for_params(&rig, &shape, &params);
        assert!(!full.is_coarse_to_fine() && fine.is_coarse_to_fine());
        let mut map = OccupancyMap::default();
        let sorted = |mut d: Vec<Detection>| {
            d.sort_by(|a, b| a.position_m.x.total_cmp(&b.position_m.x));
            d
        };
        let everywhere = sorted(full.scan(&segmentations, &[], &params, &mut map));
        let coarse_first = sorted(fine.scan(&segmentations, &[], &params, &mut map));
        assert_eq!(everywhere.len(), people.len(), "{everywhere:?}");
        assert_eq!(everywhere, coarse_first);
        for p in people {
            assert!(
                everywhere.iter().any(|d| d.position_m.distance(p) < 0.15),
                "{p:?} not found: {everywhere:?}"
            );
        }
        // A room is scanned whole.
        let room = DetectionGrid::for_params(&crate::synth::ceiling4_rig(), &shape, &params);
        assert!(!room.is_coarse_to_fine());
    }

    /// A tracked person at columns 40..60 whose arm (columns 60..68) reaches into the
    /// region of a candidate at columns 60..80 beside them: without a margin the arm is unexplained foreground of the candidate; with a margin of 0.5
    /// it is the person's, and the candidate's camera still judges it.
    #[test]
    fn the_margin_explains_what_sticks_out_of_a_known_box() {
        let (w, h) = (120, 40);
        let seg = columns(w, h, 40..68);
        let known = [Known {
            position_m: DVec2::ZERO,
            regions: vec![Some(region(40, 60, h))],
        }];
        let candidate = region(60, 80, h);
        let bare = unexplained_occupancy(&seg, &candidate, &cover(&known, 1, 0.0)[0], 0.0);
        assert_eq!(bare, Some(8.0 / 20.0));
        let widened = cover(&known, 1, 0.5);
        assert_eq!(widened[0].silhouettes, cover(&known, 1, 0.0)[0].silhouettes);
        assert_eq!(
            unexplained_occupancy(&seg, &candidate, &widened[0], 0.0),
            Some(0.0)
        );
        let overlapping = region(45, 65, h);
        assert_eq!(
            unexplained_occupancy(&seg, &overlapping, &widened[0], 0.0),
            None,
            "three quarters under the silhouette: not judged, margin or not"
        );
        let farther = region(68, 88, h);
        assert_eq!(
            unexplained_occupancy(&columns(w, h, 40..92), &farther, &widened[0], 0.0),
            Some(18.0 / 20.0),
            "past the reach (columns 30..70) a candidate keeps its own foreground"
        );
    }
}
