//! Labelled samples for training the classifiers: a cue's features in a camera with the
//! class they should get. They come from synthetic scenes with ground truth
//! (`track::labels`, written by `cuetrack cues label` as CSV) or from hand-tagged images,
//! as the paper's were: a folder with the images and a `classes.csv` of `image,class`.

use std::path::{Path, PathBuf};

use super::{Class, Rater, RatingParams, features};
use crate::cue::CueName;
use crate::files::FileError;

/// One labelled sample: a cue in a camera over one window of frame sets.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Sample {
    pub cue: CueName,
    pub camera: usize,
    /// The window's first frame set.
    pub frame: u64,
    /// How well the cue alone told the true boxes from displaced ones (in [0, 1]; 1 for a
    /// hand-tagged image).
    pub grade: f64,
    pub comparisons: u64,
    pub class: Class,
    pub features: Vec<f32>,
}

#[derive(Debug, thiserror::Error)]
pub enum SamplesError {
    #[error(transparent)]
    File(#[from] FileError),
    #[error("{path}, line {line}: {message}")]
    Parse {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("{path}: {message}")]
    Image { path: PathBuf, message: String },
}

pub const HEADER: &str = "cue,camera,frame,grade,comparisons,class,features";

/// The samples as CSV ([`HEADER`]; the features space-separated in one column).
pub fn write_csv(samples: &[Sample], mut w: impl std::io::Write) -> std::io::Result<()> {
    writeln!(w, "{HEADER}")?;
    for s in samples {
        let features: Vec<String> = s.features.iter().map(|x| format!("{x}")).collect();
        writeln!(
            w,
            "{},{},{},{:.6},{},{},{}",
            s.cue,
            s.camera,
            s.frame,
            s.grade,
            s.comparisons,
            s.class,
            features.join(" ")
        )?;
    }
    Ok(())
}

/// Reads what [`write_csv`] wrote.
pub fn read_csv(path: &Path) -> Result<Vec<Sample>, SamplesError> {
    let text = std::fs::read_to_string(path).map_err(FileError::read(path))?;
    let parse = |line: usize, message: String| SamplesError::Parse {
        path: path.to_owned(),
        line,
        message,
    };
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.trim() == HEADER => {}
        _ => return Err(parse(1, format!("expected the header {HEADER:?}"))),
    }
    let mut out = Vec::new();
    for (i, line) in lines {
        let n = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        let [cue, camera, frame, grade, comparisons, class, features] = fields[..] else {
            return Err(parse(n, format!("{} fields, expected 7", fields.len())));
        };
        let number = |what: &str, s: &str| -> Result<f64, SamplesError> {
            s.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| parse(n, format!("{what} {s:?} is not a number")))
        };
        let cue: CueName = cue.parse().map_err(|e| parse(n, e))?;
        let features: Vec<f32> = features
            .split_whitespace()
            .map(|x| number("feature", x).map(|v| v as f32))
            .collect::<Result<_, _>>()?;
        if features.len() != features::len(cue) {
            return Err(parse(
                n,
                format!(
                    "{} features; the {cue} cue has {}",
                    features.len(),
                    features::len(cue)
                ),
            ));
        }
        out.push(Sample {
            cue,
            camera: number("camera", camera)? as usize,
            frame: number("frame", frame)? as u64,
            grade: number("grade", grade)?,
            comparisons: number("comparisons", comparisons)? as u64,
            class: class.parse().map_err(|e| parse(n, e))?,
            features,
        });
    }
    Ok(out)
}

/// A cue needs at least this grade in the steady twin for its retained share to mean
/// anything (0.5 is chance).
pub const MIN_TWIN_GRADE: f64 = 0.55;

/// The grades that separate the classes of the share of its steady-light power a cue
/// retains ([`relative_to`]): below the first Very Bad, then Bad, OK, Good; at or above
/// the last Very Good.
pub const RETAINED_EDGES: [f64; 4] = [0.4, 0.6, 0.8, 0.93];

/// The class of a retained share.
pub fn class_of_retained(retained: f64) -> Class {
    Class::ALL[RETAINED_EDGES.iter().filter(|&&e| retained >= e).count()]
}

/// Samples of a scene under changing light (`lit`) graded against its steady twin (the
/// same people, seed and cameras, without the lighting events: `steady`): per cue,
/// camera and window, the share of the cue's power above chance that it retains,
/// `(g_lit - 0.5) / (g_steady - 0.5)` clamped to [0, 1], which is then the grade and sets
/// the class ([`class_of_retained`]). The twin cancels what the light does not cause:
/// where the people stand, who hides whom, how large they are in the image. Windows
/// without a twin, or whose twin grade is below [`MIN_TWIN_GRADE`], are left out.
pub fn relative_to(lit: &[Sample], steady: &[Sample]) -> Vec<Sample> {
    let twins: std::collections::BTreeMap<(CueName, usize, u64), f64> = steady
        .iter()
        .map(|s| ((s.cue, s.camera, s.frame), s.grade))
        .collect();
    lit.iter()
        .filter_map(|s| {
            let twin = *twins.get(&(s.cue, s.camera, s.frame))?;
            if twin < MIN_TWIN_GRADE {
                return None;
            }
            let retained = ((s.grade - 0.5) / (twin - 0.5)).clamp(0.0, 1.0);
            Some(Sample {
                grade: retained,
                class: class_of_retained(retained),
                ..s.clone()
            })
        })
        .collect()
}

/// The cues a single still can be rated for (the others need the frame before).
pub const STILL_CUES: [CueName; 2] = [CueName::Colour, CueName::Edges];

/// Samples of `cue` from a hand-tagged folder: `classes.csv` (`image,class`, the image's
/// path relative to the folder; a header line `image,class` is optional).
pub fn hand_tagged(dir: &Path, cue: CueName) -> Result<Vec<Sample>, SamplesError> {
    let list = dir.join("classes.csv");
    if !STILL_CUES.contains(&cue) {
        return Err(SamplesError::Image {
            path: list,
            message: format!("hand-tagged stills rate colour and edges only, not {cue}"),
        });
    }
    let text = std::fs::read_to_string(&list).map_err(FileError::read(&list))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || (i == 0 && line.eq_ignore_ascii_case("image,class")) {
            continue;
        }
        let parse = |message: String| SamplesError::Parse {
            path: list.clone(),
            line: i + 1,
            message,
        };
        let Some((image, class)) = line.rsplit_once(',') else {
            return Err(parse("expected image,class".into()));
        };
        let class: Class = class.parse().map_err(parse)?;
        let path = dir.join(image.trim());
        let rgb = image::open(&path)
            .map_err(|e| SamplesError::Image {
                path: path.clone(),
                message: e.to_string(),
            })?
            .to_rgb8();
        let mut rater = Rater::new(RatingParams::default(), vec![cue], vec![None], 1);
        let rated = rater.observe(0, &[Some(rgb)], &[None]);
        let Some((_, mut features)) = rated.into_iter().next() else {
            continue;
        };
        out.push(Sample {
            cue,
            camera: 0,
            frame: i as u64,
            grade: 1.0,
            comparisons: 0,
            class,
            features: features.remove(0),
        });
    }
    Ok(out)
}

/// A confusion matrix over the five classes: `counts[truth][predicted]`, Very Bad first.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Confusion {
    pub counts: [[usize; 5]; 5],
}

impl Confusion {
    pub fn add(&mut self, truth: Class, predicted: Class) {
        self.counts[truth as usize - 1][predicted as usize - 1] += 1;
    }

    pub fn total(&self) -> usize {
        self.counts.iter().flatten().sum()
    }

    /// The fraction classified exactly (0 when empty).
    pub fn accuracy(&self) -> f64 {
        let right: usize = (0..5).map(|i| self.counts[i][i]).sum();
        right as f64 / self.total().max(1) as f64
    }

    /// A Markdown table, rows the true classes.
    pub fn to_markdown(&self) -> String {
        let mut s = String::from(
            "| true \\ rated | very-bad | bad | ok | good | very-good |\n|---|---|---|---|---|---|\n",
        );
        for (c, row) in Class::ALL.iter().zip(&self.counts) {
            let cells: Vec<String> = row.iter().map(|n| n.to_string()).collect();
            s += &format!("| {c} | {} |\n", cells.join(" | "));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_round_trip_and_bad_lines_are_named() {
        let sample = Sample {
            cue: CueName::Motion,
            camera: 2,
            frame: 30,
            grade: 0.8125,
            comparisons: 96,
            class: Class::Ok,
            features: vec![0.5, 0.25, 0.0, 1.0, 0.125, 0.0625],
        };
        let mut text = Vec::new();
        write_csv(std::slice::from_ref(&sample), &mut text).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.csv");
        std::fs::write(&path, &text).unwrap();
        assert_eq!(read_csv(&path).unwrap(), vec![sample]);
        std::fs::write(&path, format!("{HEADER}\nmotion,0,0,0.5,24,ok,0.1 0.2\n")).unwrap();
        let e = read_csv(&path).unwrap_err().to_string();
        assert!(
            e.contains("line 2") && e.contains("motion cue has 6"),
            "{e}"
        );
        std::fs::write(
            &path,
            format!("{HEADER}\nmotion,0,0,0.5,24,meh,0.1 0.2 0 0 0 0\n"),
        )
        .unwrap();
        assert!(read_csv(&path).unwrap_err().to_string().contains("meh"));
    }

    #[test]
    fn a_twin_grades_what_the_light_costs() {
        let sample = |frame, grade| Sample {
            cue: CueName::Edges,
            camera: 1,
            frame,
            grade,
            comparisons: 32,
            class: Class::Ok,
            features: vec![0.0; 7],
        };
        let lit = [
            sample(0, 0.9),
            sample(10, 0.7),
            sample(20, 0.6),
            sample(30, 0.95),
        ];
        let steady = [
            sample(0, 0.9),
            sample(10, 0.9),
            sample(20, 0.52),
            sample(30, 0.9),
        ];
        let r = relative_to(&lit, &steady);
        assert_eq!(
            r.len(),
            3,
            "the window whose twin is near chance is left out"
        );
        assert_eq!((r[0].grade, r[0].class), (1.0, Class::VeryGood));
        assert!((r[1].grade - 0.5).abs() < 1e-9 && r[1].class == Class::Bad);
        assert_eq!(r[2].grade, 1.0, "clamped");
        assert_eq!(class_of_retained(0.1), Class::VeryBad);
        assert_eq!(class_of_retained(0.85), Class::Good);
    }

    #[test]
    fn hand_tagged_stills_give_colour_samples() {
        let dir = tempfile::tempdir().unwrap();
        image::RgbImage::from_pixel(40, 30, image::Rgb([2, 2, 2]))
            .save(dir.path().join("dark.png"))
            .unwrap();
        image::RgbImage::from_pixel(40, 30, image::Rgb([120, 100, 90]))
            .save(dir.path().join("lit.png"))
            .unwrap();
        std::fs::write(
            dir.path().join("classes.csv"),
            "image,class\ndark.png,very-bad\nlit.png,Good\n",
        )
        .unwrap();
        let s = hand_tagged(dir.path(), CueName::Colour).unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!((s[0].class, s[1].class), (Class::VeryBad, Class::Good));
        assert_eq!(
            s[0].features[0], 1.0,
            "all of the dark still is in the lowest V bin"
        );
        assert!(hand_tagged(dir.path(), CueName::Flow).is_err());
        std::fs::write(dir.path().join("classes.csv"), "missing.png,ok\n").unwrap();
        let e = hand_tagged(dir.path(), CueName::Colour)
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing.png"), "{e}");
    }
}
