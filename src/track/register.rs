//! Step 5 of [`Tracker::step`]: detections become targets (with an ID, a filter and
//! appearance models), and the particle budget is re-split N_p / N.

use glam::{DVec2, DVec3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::weigh::overlap_free;
use super::{ParticleFilter, Target, Tracker, TrackerConfig};
use crate::cue::colour::Appearance;
use crate::detect::{Detection, Known, top_occupancy};
use crate::occlusion::Region;
use crate::segment::Segmentation;
use crate::segment::light::lit_share;
use image::RgbImage;

/// Mixed into the seed for the filters of re-identified targets.
const REID_STREAMS: u64 = 0x5245_4944_0000_0000;

/// Mixes a seed and a target ID into an independent RNG stream.
fn target_rng(seed: u64, id: u64) -> ChaCha8Rng {
    let mut z = seed ^ id.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ChaCha8Rng::seed_from_u64(z ^ (z >> 31))
}

impl Tracker {
    /// Registers detections as targets, strongest first: models from the cameras where the
    /// new target is unoccluded by all other targets, old and new. A detection marked
    /// `true` is registered only if it is re-identified as a departed target.
    pub(super) fn register(
        &mut self,
        detections: &[(Detection, bool)],
        mut known: Vec<Known>,
        strict: bool,
        images: Option<&[Option<RgbImage>]>,
    ) -> Vec<u64> {
        let mut registered = Vec::new();
        let now_s = self.last_timestamp_s.unwrap_or(0.0);
        if !detections.is_empty() {
            self.refresh_cpu_cues();
        }
        let cameras = self.rig.cameras().len();
        // The lit share is measured only where `too_lit` can judge it.
        let judge_light = strict && images.is_some() && !self.starting_up();
        // Where a detection was refused as light in the frame set before.
        let lit_before = if strict {
            std::mem::take(&mut self.lit_refused)
        } else {
            Vec::new()
        };
        for (detection, only_returning) in detections {
            let position_m = detection.position_m.extend(0.0);
            let shape = self.config.shape;
            let projected = self.project(&shape, position_m);
            let regions = self.delivered(&projected);
            let mut models = vec![None; cameras];
            let mut cue_models = vec![vec![None; cameras]; self.cues.len()];
            let mut visible = vec![false; cameras];
            let mut with_model = 0;
            let mut top = (0.0, 0usize);
            let mut lit: Option<f64> = None;
            let mut shares = Vec::new();
            for c in 0..cameras {
                let (Some(region), Some(seg)) = (regions[c], &self.segmentations[c]) else {
                    continue;
                };
                let others = known.iter().filter_map(|k| k.regions[c].as_ref());
                if strict && !overlap_free(&region, others) {
                    continue;
                }
                visible[c] = true;
                top.0 += top_occupancy(seg, &region);
                top.1 += 1;
                if judge_light {
                    let others: Vec<_> = known
                        .iter()
                        .filter_map(|k| k.regions[c].map(|r| r.span))
                        .collect();
                    if let Some(share) = self.lit_share(images, c, seg, &region, &others) {
                        lit = Some(lit.map_or(share, |l| l.max(share)));
                        shares.push((c, share));
                    }
                }
                models[c] = Appearance::from_region(seg, &region);
                for (q, cue) in self.cues.iter().enumerate() {
                    if cue.needs_model() {
                        cue_models[q][c] = cue.model(c, &region, seg);
                    }
                }
                with_model += models[c].is_some() as usize;
            }
            if with_model < self.config.min_models.min(self.config.min_views) {
                continue;
            }
            if strict && self.too_short(top) {
                continue;
            }
            tracing::debug!(
                "candidate at ({:.2}, {:.2}): top band {:.2}, lit share {:?} (per camera {:?})",
                position_m.x,
                position_m.y,
                top.0 / top.1.max(1) as f64,
                lit,
                shares
            );
            if judge_light {
                let held = lit_before
                    .iter()
                    .any(|p| p.distance(detection.position_m) <= self.config.confirm_radius_m);
                if self.too_lit(lit, held) {
                    self.lit_refused.push(detection.position_m);
                    continue;
                }
            }
            // `departed` is empty while re-identification is off.
            let returning = (!self.departed.is_empty())
                .then(|| {
                    let live: Vec<&[Option<Appearance>]> =
                        self.targets.iter().map(|t| t.models.as_slice()).collect();
                    super::reid::best_match(
                        &self.departed,
                        &live,
                        &models,
                        detection.position_m,
                        now_s,
                        &self.config,
                    )
                })
                .flatten();
            if *only_returning && returning.is_none() {
                continue;
            }
            let (id, mut rng, has_moved) = match returning {
                Some((i, found)) => {
                    let departed = self.departed.remove(i);
                    tracing::debug!(
                        "target {} re-identified ({:.3}) {:.2} s and {:.2} m after it was {:?}",
                        found.id,
                        found.score,
                        found.gap_s,
                        found.distance_m,
                        departed.reason
                    );
                    self.reidentified.push(found);
                    self.reid_count += 1;
                    let rng = target_rng(self.seed ^ REID_STREAMS, self.reid_count);
                    (departed.id, rng, departed.has_moved)
                }
                None => {
                    let id = self.next_id;
                    self.next_id += 1;
                    (id, target_rng(self.seed, id), false)
                }
            };
            let sigma = DVec3::from(self.config.motion_sigma_m);
            let filter = ParticleFilter::new(
                position_m,
                self.config.min_particles_per_target,
                sigma,
                &mut rng,
            );
            self.targets.push(Target {
                id,
                position_m,
                velocity_m_s: DVec3::ZERO,
                shape,
                models,
                cue_models,
                cue_scores: Vec::new(),
                uncovered: visible.iter().map(|&v| v as u8 as f64).collect(),
                visible,
                scored_cameras: 0,
                likelihood: 0.0,
                bhattacharyya: 0.0,
                fill: 0.0,
                quality: 0.0,
                support: 1.0,
                unsupported_frames: 0,
                filter,
                rng,
                low_frames: 0,
                lit_frames: 0,
                merging_frames: 0,
                coast_frames: 0,
                outside_frames: 0,
                registered_m: detection.position_m,
                registered_s: now_s,
                has_moved,
                object_frames: 0,
                age_frames: 0,
                history: Default::default(),
                encounter: None,
            });
            self.projected.push(projected);
            known.push(Known {
                position_m: detection.position_m,
                regions,
            });
            registered.push(id);
        }
        registered
    }

    /// Re-splits the particle budget N_p / N after targets were added or removed.
    pub(super) fn split_budget(&mut self) {
        if self.targets.is_empty() {
            return;
        }
        let share = particle_share(&self.config, self.targets.len());
        for target in &mut self.targets {
            if target.filter.particles.len() != share {
                let (filter, rng) = (&mut target.filter, &mut target.rng);
                filter.resample(share, rng);
            }
        }
    }

    /// Whether a detection whose top band is `top.0` full summed over `top.1` cameras is
    /// too short for a person. What was there when tracking started is in the background
    /// model: a new object can only come later, so nothing is too short then.
    fn too_short(&self, (sum, cameras): (f64, usize)) -> bool {
        !self.starting_up() && sum < self.config.detect.min_top_occupancy * cameras as f64
    }

    /// Whether a detection whose foreground agrees with one light by `lit` (its largest
    /// share over the cameras that see it unoccluded) is light rather than a person (see
    /// [`crate::detect::DetectParams::max_lit_share`]; `held`: one near it was refused as
    /// light in the frame set before, [`crate::detect::DetectParams::held_lit_share`]);
    /// not while tracking starts, when the light is the trained background's.
    fn too_lit(&self, lit: Option<f64>, held: bool) -> bool {
        let detect = &self.config.detect;
        let max = if held {
            detect.held_lit_share.min(detect.max_lit_share)
        } else {
            detect.max_lit_share
        };
        !self.starting_up() && lit.is_some_and(|l| l > max)
    }

    /// Counts, per target, the frame sets in a row in which its box (`regions`, at the new
    /// estimates) is light rather than a person in every camera that sees it: its lit
    /// share above [`crate::detect::DetectParams::max_lit_share`] in each of at least
    /// [`TrackerConfig::min_views`] cameras. A filter that has slid off its person onto a
    /// pool of light scores well on it (lit floor is foreground, and of the floor's colours
    /// where the clothes are like them), but a person is a person in some view. Counted
    /// only where the light can be judged (this frame set's images at hand, tracking
    /// started); elsewhere the count starts again.
    pub(super) fn update_lit(
        &mut self,
        images: Option<&[Option<RgbImage>]>,
        regions: &[Vec<Option<Region>>],
    ) {
        let judge = self.config.lit_frames > 0 && images.is_some() && !self.starting_up();
        let max = self.config.detect.max_lit_share;
        let lit: Vec<bool> = (0..self.targets.len())
            .map(|i| {
                judge && {
                    let mut views = 0;
                    let all_lit = (0..self.rig.cameras().len()).all(|c| {
                        let (Some(region), Some(seg)) = (regions[i][c], &self.segmentations[c])
                        else {
                            return true;
                        };
                        if !self.targets[i].visible[c] {
                            return true;
                        }
                        let others: Vec<_> = regions
                            .iter()
                            .enumerate()
                            .filter(|&(j, _)| j != i)
                            .filter_map(|(_, r)| r[c].map(|r| r.span))
                            .collect();
                        match self.lit_share(images, c, seg, &region, &others) {
                            Some(share) if share > max => {
                                views += 1;
                                true
                            }
                            // A view without enough foreground to say: not counted.
                            None => true,
                            Some(_) => false,
                        }
                    });
                    all_lit && views >= self.config.min_views
                }
            })
            .collect();
        for (target, lit) in self.targets.iter_mut().zip(lit) {
            target.lit_frames = if lit { target.lit_frames + 1 } else { 0 };
        }
    }

    /// Per camera `c`: [`crate::segment::light::lit_share`] of a detection's `region`, where
    /// this frame set's image is at hand (not from camera nodes, which send labels).
    fn lit_share(
        &self,
        images: Option<&[Option<RgbImage>]>,
        c: usize,
        seg: &Segmentation,
        region: &Region,
        others: &[crate::occlusion::Span],
    ) -> Option<f64> {
        let image = images?.get(c)?.as_ref()?;
        let light = self.lights.get(c).copied().unwrap_or_default();
        let local = self.local_lights.get(c).and_then(Option::as_ref);
        lit_share(
            image,
            self.background.cameras.get(c)?,
            &light,
            local,
            seg,
            &region.span,
            others,
        )
    }

    /// Registers a target at `position_m` now (for benchmarks and tests), with models
    /// sampled from the current segmentation in every camera that sees it, overlapped by
    /// other targets or not.
    pub fn register_at(&mut self, position_m: DVec2) -> Option<u64> {
        let known = self.known_targets();
        let detection = Detection {
            position_m,
            occupancy: 1.0,
        };
        let id = self
            .register(&[(detection, false)], known, false, None)
            .first()
            .copied();
        self.split_budget();
        id
    }
}

/// The particles each of `targets` filters gets: N_p / N, raised to the per-target
/// minimum, capped at the per-target maximum.
pub fn particle_share(config: &TrackerConfig, targets: usize) -> usize {
    (config.particles / targets.max(1))
        .max(config.min_particles_per_target)
        .min(config.max_particles_per_target)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_budget_splits_with_a_floor_and_a_cap() {
        let config = TrackerConfig {
            particles: 2000,
            min_particles_per_target: 20,
            max_particles_per_target: 500,
            ..TrackerConfig::default()
        };
        assert_eq!(particle_share(&config, 1), 500, "capped");
        assert_eq!(particle_share(&config, 8), 250, "N_p / N");
        assert_eq!(particle_share(&config, 100), 20, "N_p / N at the floor");
        assert_eq!(
            particle_share(&config, 400),
            20,
            "the floor: the total grows"
        );
        assert_eq!(particle_share(&TrackerConfig::default(), 1), 2000);
        assert_eq!(particle_share(&TrackerConfig::default(), 100), 50);
        let inverted = TrackerConfig {
            max_particles_per_target: 10,
            ..config
        };
        assert!(inverted.validate().is_err());
    }
}
