//! Where a step's results go: the robot link (whose safety stop watches them), the camera
//! nodes' targets topic, the web GUI, the tracks file and the recording.

use std::path::Path;
use std::sync::Arc;

use image::RgbImage;

use super::{Ready, ServeConfig, ServeError, random_token};
use crate::gui::truth::LiveScore;
use crate::gui::{Controls, ForegroundMask, GuiServer, SceneView, ViewBuilder};
use crate::link::safety::SafetyConfig;
use crate::link::{LinkServer, Snapshot, TargetSnapshot};
use crate::node::TargetsPublisher;
use crate::output::TracksWriter;
use crate::output::recording::Recorder;
use crate::rig::Rig;
use crate::track::{HealthState, Input, StepReport, Tracker};

/// Every output of a running `serve`.
pub struct Sinks {
    link: LinkServer,
    gui: GuiServer,
    targets_out: Option<TargetsPublisher>,
    tracks: Option<TracksWriter>,
    recorder: Option<Recorder>,
    views: ViewBuilder,
    score: Option<LiveScore>,
    token: String,
}

impl Sinks {
    /// Opens the recording, starts the link and the GUI (sharing `controls`), creates the
    /// tracks file and reads the ground truth.
    pub fn open(
        config: &ServeConfig,
        tracker: &Tracker,
        targets_out: Option<TargetsPublisher>,
        controls: Arc<Controls>,
    ) -> Result<Sinks, ServeError> {
        let rig = tracker.rig();
        let recorder = match &config.record {
            Some(dir) => {
                let recorder = Recorder::create(
                    dir,
                    rig,
                    tracker.background(),
                    &config.tracker,
                    config.seed,
                    &tracker.backend_name(),
                )
                .map_err(ServeError::Record)?;
                tracing::info!("recording to {}", dir.display());
                Some(recorder)
            }
            None => None,
        };
        let token = config.control_token()?.unwrap_or_else(random_token);
        let link = start_link(config, rig, &token)?;
        let shape = &config.tracker.shape;
        let scene = SceneView::new(
            rig,
            tracker.grid(),
            [shape.size_x_m, shape.size_y_m, shape.height_m],
            glam::DVec2::from(config.robot.position_m),
            config.robot.radius_m,
        );
        let gui = GuiServer::start(
            &config.gui,
            &scene,
            controls,
            link.handle(),
            tracker.backend_name(),
            crate::gui::GuiOptions {
                limits: config.limits.clone(),
                hosts: config.gui_hosts.clone(),
            },
        )?;
        let tracks = match &config.out {
            Some(path) => Some(TracksWriter::create(path).map_err(ServeError::Tracks)?),
            None => None,
        };
        let score = match &config.ground_truth {
            Some(path) => Some(live_score(path, config, rig)?),
            None => None,
        };
        Ok(Sinks {
            link,
            gui,
            targets_out,
            tracks,
            recorder,
            views: ViewBuilder::default(),
            score,
            token,
        })
    }

    /// Where the link and the GUI listen, and the control token.
    pub fn ready(&self) -> Ready {
        Ready {
            link: self.link.local_addr(),
            gui: self.gui.local_addr(),
            token: self.token.clone(),
        }
    }

    /// Why the frame sets stopped coming, for the GUI (`None` once they come again).
    pub fn set_notice(&self, notice: Option<String>) {
        self.gui.set_notice(notice);
    }

    /// Marks in the recording that a trained background went into use at frame set
    /// `index`.
    /// The input started over at frame set `index`, and the tracker with it.
    pub fn restarted(&mut self, index: u64) {
        if let Some(r) = self.recorder.as_mut()
            && let Err(e) = r.restarted(index)
        {
            tracing::error!("recording: {e}; recording stops, tracking goes on");
            self.recorder = None;
        }
    }

    pub fn retrained(&mut self, index: u64) {
        if let Some(r) = self.recorder.as_mut()
            && let Err(e) = r.retrained(index)
        {
            tracing::error!("recording: {e}; recording stops, tracking goes on");
            self.recorder = None;
        }
    }

    /// Publishes what `tracker` made of `set` (its step returned `report`) at `now_s` on
    /// the wall clock. Only the tracks file failing ends the run: the robot's safety does
    /// not depend on the recording.
    pub fn publish(
        &mut self,
        tracker: &Tracker,
        set: Input,
        report: &StepReport,
        now_s: f64,
    ) -> Result<(), ServeError> {
        if let Some(tracks) = self.tracks.as_mut() {
            tracks
                .write(set.index(), tracker)
                .map_err(ServeError::Tracks)?;
        }
        self.link.publish(snapshot(tracker, &set));
        if let Some(out) = &self.targets_out {
            out.publish(&self.link.handle().targets_reply());
        }
        let mut view = self.views.build(tracker, &set, report, now_s);
        view.truth = self.score.as_mut().map(|s| s.update(set.index(), tracker));
        let masks = foreground_masks(tracker);
        let (index, timestamp_s) = (set.index(), set.timestamp_s());
        let images: Vec<Option<Arc<RgbImage>>> = match set {
            Input::Images(set) => set.images.into_iter().map(|i| i.map(Arc::new)).collect(),
            Input::Feeds(set) => vec![None; set.feeds.len()],
        };
        if let Some(r) = self.recorder.as_mut()
            && let Err(e) = r.record(index, timestamp_s, &images, tracker)
        {
            tracing::error!("recording: {e}; recording stops, tracking goes on");
            self.recorder = None;
        }
        self.gui.publish(view, images, masks);
        Ok(())
    }

    /// Stops the GUI and the link and finishes the recording.
    pub fn shutdown(self) {
        self.gui.shutdown();
        self.link.shutdown();
        if let Some(r) = self.recorder {
            match r.finish() {
                Ok(n) => tracing::info!("recorded {n} frame sets"),
                Err(e) => tracing::error!("recording: {e}"),
            }
        }
    }
}

/// The robot link, with the scene it describes to its clients.
fn start_link(config: &ServeConfig, rig: &Rig, token: &str) -> Result<LinkServer, ServeError> {
    let link = LinkServer::start_with(
        &config.link,
        SafetyConfig {
            robot_m: glam::DVec2::from(config.robot.position_m),
            radius_m: config.robot.radius_m,
            watchdog_s: config.robot.watchdog_ms / 1e3,
            token: token.to_string(),
        },
        config.limits.clone(),
    )?;
    link.set_scene(crate::link::protocol::SceneInfo {
        cameras: rig.cameras().iter().map(|c| c.name().to_owned()).collect(),
        area_m: rig.area().vertex_pairs_m(),
        robot_m: config.robot.position_m,
        radius_m: config.robot.radius_m,
    });
    Ok(link)
}

/// The frame set as the link serves it.
pub fn snapshot(tracker: &Tracker, set: &Input) -> Snapshot {
    let cameras = tracker.rig().cameras();
    let health = tracker.camera_health();
    // A drifted camera counts as lost: its frames do not say where anyone is.
    let lost = |c: usize| {
        matches!(
            health.get(c).map(|h| h.state),
            Some(HealthState::Lost | HealthState::Drifted)
        ) || !set.delivered().get(c).copied().unwrap_or(false)
    };
    Snapshot {
        frame: set.index(),
        timestamp_s: set.timestamp_s(),
        cameras_live: (0..cameras.len()).filter(|&c| !lost(c)).count(),
        cameras_lost: (0..cameras.len())
            .filter(|&c| lost(c))
            .map(|c| cameras[c].name().to_string())
            .collect(),
        camera_faults: cameras
            .iter()
            .zip(set.missing())
            .zip(&health)
            .filter_map(|((c, why), h)| match (why, h.state) {
                (Some(w), _) => Some(format!("{}: {w}", c.name())),
                (None, HealthState::Drifted) => Some(format!(
                    "{}: {}",
                    c.name(),
                    h.reason.as_deref().unwrap_or("drifted")
                )),
                _ => None,
            })
            .collect(),
        camera_health: cameras
            .iter()
            .map(|c| c.name().to_owned())
            .zip(health.iter().cloned())
            .collect(),
        targets: tracker
            .reported_targets()
            .map(|t| TargetSnapshot {
                id: t.id,
                position_m: t.position_m.to_array(),
                velocity_m_s: t.velocity_m_s.to_array(),
                visible_cameras: tracker
                    .rig()
                    .cameras()
                    .iter()
                    .zip(&t.visible)
                    .filter(|(_, v)| **v)
                    .map(|(c, _)| c.name().to_owned())
                    .collect(),
            })
            .collect(),
        cues: tracker.ratings_by_camera(),
        background: tracker
            .rig()
            .cameras()
            .iter()
            .map(|c| c.name().to_owned())
            .zip(tracker.background_states())
            .collect(),
    }
}

/// The ground truth at `path` and the scene's length (its frame sets per pass: the input's
/// own count where it says, else one past the truth's last frame).
fn live_score(path: &Path, config: &ServeConfig, rig: &Rig) -> Result<LiveScore, ServeError> {
    let truth = crate::eval::TrackTable::read(path).map_err(ServeError::Truth)?;
    let from_truth = truth.frames.keys().next_back().map_or(1, |f| f + 1);
    let frames = super::input::replay_length(config, rig).unwrap_or(from_truth);
    Ok(LiveScore::new(truth, frames))
}

/// The GUI's mask layer shows pixels absorbed into the background this long.
const ABSORBED_SHOWN_S: f32 = 1.0;

/// The latest segmentation of every camera, for the GUI's mask layer (`None` where the
/// camera was lost or the labels stayed on the GPU).
fn foreground_masks(tracker: &Tracker) -> Vec<Option<Arc<ForegroundMask>>> {
    let mut masks: Vec<Option<Arc<ForegroundMask>>> = tracker
        .segmentations()
        .iter()
        .enumerate()
        .map(|(c, s)| {
            s.as_ref().map(|s| {
                let light = tracker.lights().get(c).copied().unwrap_or_default();
                let local = tracker.local_lights().get(c).and_then(Option::as_ref);
                Arc::new(ForegroundMask {
                    width_px: s.width_px,
                    height_px: s.height_px,
                    labels: s.labels.clone(),
                    upkeep: tracker.upkeep_marks(c, ABSORBED_SHOWN_S),
                    local_light_tiles: local
                        .map(|l| l.followed_spans(&light, (s.width_px, s.height_px)))
                        .unwrap_or_default(),
                })
            })
        })
        .collect();
    masks.resize(tracker.rig().cameras().len(), None);
    masks
}
