//! The online rating of the cues: a classifier that says Bad for a camera drops the cue
//! there, and only there; a model file round-trips through LIBSVM's format; the built-in
//! models load.

use cuetrack::cue::CueName;
use cuetrack::rating::{self, Class, Classifier, Rater, RatingParams};
use image::{Rgb, RgbImage};

/// A textured frame at `level` of full brightness.
fn frame(level: f32) -> RgbImage {
    RgbImage::from_fn(160, 120, |x, y| {
        let v = if (x / 8 + y / 8) % 2 == 0 {
            200.0
        } else {
            90.0
        };
        let v = (v * level) as u8;
        Rgb([v, (v as f32 * 0.9) as u8, (v as f32 * 0.8) as u8])
    })
}

/// An edges classifier that learnt: dark frames Very Bad, lit ones Very Good.
fn edges_model() -> Classifier {
    let mut samples = Vec::new();
    for i in 0..40 {
        let level = 0.02 + i as f32 * 0.025;
        let class = if level < 0.3 {
            Class::VeryBad
        } else {
            Class::VeryGood
        };
        // Each level rated first, and rated after a frame of another light (a jump).
        for before in [None, Some(0.05), Some(1.0)] {
            let mut rater =
                Rater::new(RatingParams::default(), vec![CueName::Edges], vec![None], 1);
            if let Some(b) = before {
                rater.observe(0, &[Some(frame(b))], &[None]);
            }
            let (_, features) = rater.observe(10, &[Some(frame(level))], &[None]).remove(0);
            samples.push((features[0].clone(), class));
        }
    }
    Classifier::train(&samples).unwrap().0
}

#[test]
fn a_cue_rated_bad_in_one_camera_is_dropped_there_only() {
    let dir = tempfile::tempdir().unwrap();
    edges_model().save(&dir.path().join("edges.model")).unwrap();
    let models = rating::load_models(&[CueName::Edges], Some(dir.path())).unwrap();
    let params = RatingParams {
        every_frames: 5,
        ..RatingParams::default()
    };
    let mut rater = Rater::new(params, vec![CueName::Edges], models, 3);
    let lit = || Some(frame(1.0));
    rater.observe(0, &[Some(frame(0.05)), lit(), lit()], &[None, None, None]);
    assert_eq!(rater.weight(0, CueName::Edges), 0.0, "dark camera: dropped");
    assert_eq!(rater.weight(1, CueName::Edges), 1.0);
    assert_eq!(rater.weight(2, CueName::Edges), 1.0);
    assert_eq!(rater.ratings()[0][0].class, Some(Class::VeryBad));
    assert!(!rater.all_dropped());
    // The light comes back in camera 0: the jump of its V histogram re-rates it at once,
    // not at the next multiple of five.
    let rated = rater.observe(1, &[lit(), lit(), lit()], &[None, None, None]);
    assert_eq!(rated.iter().map(|(c, _)| *c).collect::<Vec<_>>(), vec![0]);
    assert_eq!(
        rater.weight(0, CueName::Edges),
        1.0,
        "Very Good brings it back"
    );
    // Every camera dark: every cue is dropped everywhere.
    let dark = || Some(frame(0.05));
    rater.observe(5, &[dark(), dark(), dark()], &[None, None, None]);
    assert!(rater.all_dropped());
}

#[test]
fn the_built_in_models_load_and_a_bad_models_folder_is_named() {
    let models = rating::load_models(&CueName::ALL, None).unwrap();
    assert_eq!(models.len(), 4);
    assert!(models.iter().all(Option::is_some));
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("motion.model"), "svm_type c_svc\ngarbage\n").unwrap();
    let e = rating::load_models(&CueName::ALL, Some(dir.path())).unwrap_err();
    assert!(e.to_string().contains("motion.model"), "{e}");
}
