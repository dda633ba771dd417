//! `cuetrack cues`: calibration, labels, the rating SVMs.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Subcommand;

use cuetrack::cue::CueName;
use cuetrack::eval::{ObjectTable, TrackTable};
use cuetrack::scene::ScenePaths;
use cuetrack::track::{self, Tracker, TrackerConfig};

pub(crate) fn cues_command(command: CuesCommand) -> Result<()> {
    match command {
        CuesCommand::Calibrate { scene, json } => calibrate_command(&scene, json),
        CuesCommand::Label {
            scene,
            steady_twin,
            out,
        } => label_command(&scene, steady_twin.as_deref(), &out),
        CuesCommand::Train {
            cue,
            data,
            out,
            json,
        } => train_command(cue, &data, &out, json),
        CuesCommand::Test {
            cue,
            model,
            data,
            json,
        } => test_command(cue, model.as_deref(), &data, json),
        CuesCommand::Rate {
            input,
            rig,
            background,
            frames,
            every,
            models,
            json,
        } => rate_command(&input, rig, background, frames, every, models, json),
    }
}

/// `cues calibrate`: each cue's scores at the true and at displaced positions.
fn calibrate_command(scene: &SceneArgs, json: bool) -> Result<()> {
    let (mut tracker, mut source, (truth, objects)) = open_scene(scene)?;
    let report = track::calibrate::calibrate(
        &mut tracker,
        source.as_mut(),
        &truth,
        &objects,
        scene.frames,
    )?;
    if json {
        outln!("{}", serde_json::to_string(&report)?)?;
    } else {
        outln!("cue      samples  1-g true  1-g @0.1m  @0.2m  @0.3m  lambda")?;
        for c in &report {
            let d = &c.displaced_disagreement;
            outln!(
                "{:<8} {:>7}  {:>8.4}  {:>9.4}  {:>5.4}  {:>5.4}  {:.4}",
                c.cue.as_str(),
                c.samples,
                c.true_disagreement,
                d[0],
                d[1],
                d[2],
                c.lambda
            )?;
        }
    }
    Ok(())
}

/// `cues label`: labels for the rating classifiers, from a scene (or a labels CSV), made
/// relative to a steady twin where one is given.
fn label_command(scene: &SceneArgs, steady_twin: Option<&Path>, out: &Path) -> Result<()> {
    use cuetrack::rating::samples;
    let labelled = |path: &Path| -> Result<Vec<samples::Sample>> {
        if path.is_file() {
            Ok(samples::read_csv(path)?)
        } else {
            label_scene(&SceneArgs {
                input: path.to_owned(),
                ..scene.clone()
            })
        }
    };
    let mut samples = labelled(&scene.input)?;
    if let Some(twin) = steady_twin {
        let steady = labelled(twin)?;
        samples = samples::relative_to(&samples, &steady);
    }
    let file = std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?;
    let mut w = std::io::BufWriter::new(file);
    cuetrack::rating::samples::write_csv(&samples, &mut w)
        .and_then(|_| w.flush())
        .with_context(|| format!("writing {}", out.display()))?;
    eprintln!("{} samples in {}", samples.len(), out.display());
    Ok(())
}

/// `cues train`: a cue's rating classifier from labelled samples.
fn train_command(cue: CueName, data: &[PathBuf], out: &Path, json: bool) -> Result<()> {
    let samples = load_samples(data, cue)?;
    let pairs: Vec<(Vec<f32>, cuetrack::rating::Class)> =
        samples.into_iter().map(|s| (s.features, s.class)).collect();
    let (model, report) = cuetrack::rating::Classifier::train(&pairs)
        .with_context(|| format!("training the {cue} classifier"))?;
    model.save(out)?;
    if json {
        outln!("{}", serde_json::to_string(&report)?)?;
    } else {
        outln!(
            "{cue}: {} samples (per class, very bad first: {:?}); C = {}, gamma = {}, classes {}; cross-validated accuracy {:.3}; model in {}",
            report.samples,
            report.per_class,
            report.c,
            report.gamma,
            if report.balanced {
                "weighted by frequency"
            } else {
                "unweighted"
            },
            report.cv_accuracy,
            out.display()
        )?;
    }
    Ok(())
}

/// `cues test`: a classifier's accuracy and confusion on labelled samples.
fn test_command(cue: CueName, model: Option<&Path>, data: &[PathBuf], json: bool) -> Result<()> {
    use cuetrack::rating::{self, samples::Confusion};
    let n = rating::features::len(cue);
    let classifier = match model {
        Some(path) => rating::Classifier::load(path, n)?,
        None => rating::Classifier::read(
            rating::builtin_model(cue).as_bytes(),
            &format!("built-in {cue}"),
            n,
        )?,
    };
    let mut confusion = Confusion::default();
    for s in load_samples(data, cue)? {
        confusion.add(s.class, classifier.classify(&s.features));
    }
    if json {
        outln!(
            "{}",
            serde_json::json!({"cue": cue, "samples": confusion.total(), "accuracy": confusion.accuracy(), "confusion": confusion.counts})
        )?;
    } else {
        outln!(
            "{cue}: {} samples, accuracy {:.3}\n{}",
            confusion.total(),
            confusion.accuracy(),
            confusion.to_markdown()
        )?;
    }
    Ok(())
}

#[derive(Subcommand)]
pub(crate) enum CuesCommand {
    /// Labels a scene with ground truth for the rating classifiers: per window of
    /// `[rating] every_frames` frame sets, camera and cue, how well the cue alone tells
    /// every visible person's true box from displaced ones, its class, and the features
    /// at the window's start (CSV).
    ///
    /// With --steady-twin, the grades are against the same scene without its lighting
    /// events: the share of its steady-light power each cue retains (see docs/DESIGN.md,
    /// "Adaptive fusion").
    Label {
        #[command(flatten)]
        scene: SceneArgs,
        /// The scene's steady twin: a synth output or its `cues label` CSV. INPUT may
        /// then be a `cues label` CSV too. Default: none, the grades are absolute.
        #[arg(long)]
        steady_twin: Option<PathBuf>,
        /// Where the labelled samples go (CSV).
        #[arg(long)]
        out: PathBuf,
    },
    /// Trains a cue's five-class SVM (RBF; C, gamma and the class weighting by 5-fold
    /// cross-validation) and writes it in LIBSVM's model format.
    Train {
        /// The cue whose classifier is trained: colour, edges, motion or flow.
        #[arg(long)]
        cue: CueName,
        /// Labelled samples (`cues label` CSV), synth outputs (labelled on the fly), or
        /// hand-tagged folders (images and a classes.csv of image,class).
        #[arg(long, num_args = 1.., required = true)]
        data: Vec<PathBuf>,
        /// The model file to write (LIBSVM's format).
        #[arg(long)]
        out: PathBuf,
        /// Print the training report as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// A model against labelled samples it was not trained on: accuracy and the
    /// confusion matrix.
    Test {
        /// The cue whose classifier is tested: colour, edges, motion or flow.
        #[arg(long)]
        cue: CueName,
        /// A LIBSVM model file (default: the built-in one).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Labelled samples, as for `cues train`: `cues label` CSVs, synth outputs or
        /// hand-tagged folders.
        #[arg(long, num_args = 1.., required = true)]
        data: Vec<PathBuf>,
        /// Print one JSON object: accuracy and the confusion matrix.
        #[arg(long)]
        json: bool,
    },
    /// Rates every cue in every camera of an input every K frame sets (and at once when
    /// a camera's V histogram jumps) and prints the classes.
    Rate {
        /// Input: a synth output, a recording, or a folder of per-camera image folders
        /// or videos.
        #[arg(long)]
        input: PathBuf,
        /// Default: INPUT/rig.toml.
        #[arg(long)]
        rig: Option<PathBuf>,
        /// The cameras' background (a model or empty-scene frames), which the lens
        /// features compare the frames with (default: INPUT/background where it exists;
        /// without one those features are neutral).
        #[arg(long)]
        background: Option<PathBuf>,
        /// Stop after this many frame sets (default: all of them).
        #[arg(long)]
        frames: Option<u64>,
        /// Rate every this many frame sets (default: the config's, 10).
        #[arg(long)]
        every: Option<u32>,
        /// A folder of NAME.model files replacing the built-in models (default: the
        /// built-in ones).
        #[arg(long)]
        models: Option<PathBuf>,
        /// One JSON object per rating.
        #[arg(long)]
        json: bool,
    },
    /// Scores every person's true box and boxes displaced from it with each cue, and
    /// prints the likelihood variance lambda that fits (the mean disagreement at the true
    /// box over 2).
    Calibrate {
        #[command(flatten)]
        scene: SceneArgs,
        /// One JSON object.
        #[arg(long)]
        json: bool,
    },
}

/// A synth output (frames, rig.toml, background/, gt.csv), or any input with --rig,
/// --background and --gt.
#[derive(clap::Args, Clone)]
pub(crate) struct SceneArgs {
    /// A synth output, or any input with --rig, --background and --gt.
    #[arg(long)]
    input: PathBuf,
    /// Rig file (TOML; default: INPUT/rig.toml).
    #[arg(long)]
    rig: Option<PathBuf>,
    /// Background model or empty-scene frames (default: INPUT/background).
    #[arg(long)]
    background: Option<PathBuf>,
    /// Ground truth, frame,id,x,y,z CSV or MOTChallenge 3D rows (default: INPUT/gt.csv).
    #[arg(long)]
    gt: Option<PathBuf>,
    /// Only the first this many frame sets (default: all).
    #[arg(long)]
    frames: Option<u64>,
}

/// A scene's truth: the people, and the solid objects where it lists them.
type Truth = (TrackTable, ObjectTable);

/// A scene with ground truth opened for the cue commands: a CPU tracker with every cue,
/// its frame source and its truth.
pub(crate) fn open_scene(
    scene: &SceneArgs,
) -> Result<(Tracker, Box<dyn cuetrack::source::FrameSource>, Truth)> {
    let opened = ScenePaths::of(
        &scene.input,
        scene.rig.as_deref(),
        scene.background.as_deref(),
    )
    .open()?;
    let truth = opened.truth(scene.gt.as_deref())?;
    let objects = opened.objects()?;
    let source = opened.source()?;
    let mut config = TrackerConfig::default();
    config.cue.enabled = CueName::ALL.to_vec();
    let tracker = Tracker::new(opened.rig, opened.background, config, 1);
    Ok((tracker, source, (truth, objects)))
}

/// Labels a scene (see `cues label`) with every cue.
pub(crate) fn label_scene(scene: &SceneArgs) -> Result<Vec<cuetrack::rating::samples::Sample>> {
    let (mut tracker, mut source, (truth, objects)) = open_scene(scene)?;
    let params = tracker.config().rating.clone();
    Ok(track::labels::label(
        &mut tracker,
        source.as_mut(),
        &truth,
        &objects,
        &params,
        scene.frames,
    )?)
}

/// The samples of `cue` in every one of `data`: a `cues label` CSV, a hand-tagged folder
/// (with classes.csv) or a synth output (labelled now).
pub(crate) fn load_samples(
    data: &[PathBuf],
    cue: CueName,
) -> Result<Vec<cuetrack::rating::samples::Sample>> {
    use cuetrack::rating::samples;
    let mut out = Vec::new();
    for path in data {
        let found = if path.is_file() {
            samples::read_csv(path)?
        } else if path.join("classes.csv").is_file() {
            samples::hand_tagged(path, cue)?
        } else if path.join("gt.csv").is_file() {
            label_scene(&SceneArgs {
                input: path.clone(),
                rig: None,
                background: None,
                gt: None,
                frames: None,
            })?
        } else {
            bail!(
                "{}: expected a samples CSV, a folder with classes.csv, or a synth output with gt.csv",
                path.display()
            );
        };
        out.extend(found.into_iter().filter(|s| s.cue == cue));
    }
    if out.is_empty() {
        bail!("no {cue} samples in {data:?}");
    }
    Ok(out)
}

pub(crate) fn rate_command(
    input: &Path,
    rig: Option<PathBuf>,
    background: Option<PathBuf>,
    frames: Option<u64>,
    every: Option<u32>,
    models: Option<PathBuf>,
    json: bool,
) -> Result<()> {
    use cuetrack::rating::{self, Rater, RatingParams};
    let paths = ScenePaths::of(input, rig.as_deref(), background.as_deref());
    let rig = paths.load_rig()?;
    let background = if background.is_some() || input.join("background").exists() {
        Some(paths.load_background(&rig)?)
    } else {
        None
    };
    let mut source = paths.open_source(&rig)?;
    let mut params = RatingParams::default();
    if let Some(k) = every {
        params.every_frames = k;
    }
    params.models = models;
    params.validate()?;
    let cues = CueName::ALL.to_vec();
    let classifiers = rating::load_models(&cues, params.models.as_deref())?;
    let names: Vec<String> = rig.cameras().iter().map(|c| c.name().to_owned()).collect();
    let mut rater = Rater::new(params, cues, classifiers, names.len());
    if let Some(background) = &background {
        rater.set_backgrounds(background);
    }
    let mut state: Vec<Option<cuetrack::features::CameraFrames>> = vec![None; names.len()];
    let mut done = 0u64;
    while let Some(set) = source.next_set()? {
        if frames.is_some_and(|n| done >= n) {
            break;
        }
        done += 1;
        cuetrack::features::advance_all(&mut state, &set.images);
        let rated = rater.observe(set.index, &set.images, &state);
        let ratings = rater.ratings();
        for (c, _) in rated {
            if json {
                outln!(
                    "{}",
                    serde_json::json!({"frame": set.index, "camera": names[c], "cues": ratings[c]})
                )?;
            } else {
                let cells: Vec<String> = ratings[c]
                    .iter()
                    .map(|r| {
                        let class = r.class.map(|c| c.as_str()).unwrap_or("-");
                        format!("{}={class} ({:.2})", r.cue, r.weight)
                    })
                    .collect();
                outln!(
                    "frame {:>5}  {:<14} {}",
                    set.index,
                    names[c],
                    cells.join("  ")
                )?;
            }
        }
    }
    Ok(())
}
