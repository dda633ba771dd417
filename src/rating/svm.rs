//! One cue's five-class classifier: a C-SVC with an RBF kernel (`libsvm-rs`, a pure-Rust
//! port of LIBSVM), C, gamma and the class weighting (every sample alike, or classes
//! weighted inversely to their frequency) chosen by stratified cross-validation on a grid. Models are LIBSVM's own text format, so LIBSVM
//! and scikit-learn users can read them; the labels are the class numbers 1..=5
//! ([`Class::label`]).

use std::io::{BufRead, Write};
use std::path::Path;

use libsvm_rs::{KernelType, SvmModel, SvmNode, SvmParameter, SvmProblem, SvmType};

use super::Class;

/// The grid searched: C = 2^k and gamma = 2^k for these k.
pub const C_EXPONENTS: [i32; 6] = [-1, 1, 3, 5, 7, 9];
pub const GAMMA_EXPONENTS: [i32; 6] = [-5, -3, -1, 1, 3, 5];
/// Cross-validation folds.
pub const FOLDS: usize = 5;

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("SVM model {what}: {source}")]
    Svm {
        what: String,
        source: libsvm_rs::SvmError,
    },
    #[error("SVM model {what}: {message}")]
    Invalid { what: String, message: String },
}

/// A trained classifier of one cue.
#[derive(Debug, Clone)]
pub struct Classifier {
    model: SvmModel,
}

/// What the training chose and how well it did under cross-validation.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TrainReport {
    pub samples: usize,
    /// Samples per class, Very Bad first.
    pub per_class: [usize; 5],
    pub c: f64,
    pub gamma: f64,
    /// Whether the classes were weighted inversely to their frequency (else every sample
    /// weighs the same).
    pub balanced: bool,
    /// Fraction of samples the cross-validation classified exactly.
    pub cv_accuracy: f64,
}

fn nodes(x: &[f32]) -> Vec<SvmNode> {
    x.iter()
        .enumerate()
        .map(|(i, &v)| SvmNode {
            index: i as i32 + 1,
            value: v as f64,
        })
        .collect()
}

impl Classifier {
    /// Trains on `(features, class)` samples, all of one length: the grid's C, gamma and
    /// weighting with the best cross-validated accuracy. Needs at least two classes among
    /// them.
    pub fn train(samples: &[(Vec<f32>, Class)]) -> Result<(Classifier, TrainReport), ModelError> {
        let invalid = |message: String| ModelError::Invalid {
            what: "training".into(),
            message,
        };
        let Some(first) = samples.first() else {
            return Err(invalid("no samples".into()));
        };
        if samples.iter().any(|(x, _)| x.len() != first.0.len()) {
            return Err(invalid("samples of different lengths".into()));
        }
        let mut per_class = [0usize; 5];
        for (_, c) in samples {
            per_class[*c as usize - 1] += 1;
        }
        if per_class.iter().filter(|&&n| n > 0).count() < 2 {
            return Err(invalid(format!(
                "the samples hold fewer than two classes (per class: {per_class:?})"
            )));
        }
        let problem = SvmProblem {
            labels: samples.iter().map(|(_, c)| c.label()).collect(),
            instances: samples.iter().map(|(x, _)| nodes(x)).collect(),
        };
        let present = per_class.iter().filter(|&&n| n > 0).count() as f64;
        let balanced: Vec<(i32, f64)> = Class::ALL
            .iter()
            .zip(per_class)
            .filter(|(_, n)| *n > 0)
            .map(|(c, n)| (*c as i32, samples.len() as f64 / (present * n as f64)))
            .collect();
        let param = |c: f64, gamma: f64, balance: bool| SvmParameter {
            svm_type: SvmType::CSvc,
            kernel_type: KernelType::Rbf,
            c,
            gamma,
            weight: if balance {
                balanced.clone()
            } else {
                Vec::new()
            },
            ..SvmParameter::default()
        };
        libsvm_rs::set_quiet(true);
        let folds = FOLDS.min(samples.len());
        let mut best = (f64::NEG_INFINITY, 0.0, 0.0, false);
        for balance in [false, true] {
            for &ce in &C_EXPONENTS {
                for &ge in &GAMMA_EXPONENTS {
                    let (c, gamma) = (2f64.powi(ce), 2f64.powi(ge));
                    let p = param(c, gamma, balance);
                    p.validate().map_err(|source| ModelError::Svm {
                        what: "parameters".into(),
                        source,
                    })?;
                    let predicted =
                        libsvm_rs::cross_validation::svm_cross_validation(&problem, &p, folds);
                    let right = predicted
                        .iter()
                        .zip(&problem.labels)
                        .filter(|(a, b)| a == b)
                        .count();
                    let accuracy = right as f64 / samples.len() as f64;
                    if accuracy > best.0 {
                        best = (accuracy, c, gamma, balance);
                    }
                }
            }
        }
        let (cv_accuracy, c, gamma, balanced) = best;
        let model = libsvm_rs::train::svm_train(&problem, &param(c, gamma, balanced));
        Ok((
            Classifier { model },
            TrainReport {
                samples: samples.len(),
                per_class,
                c,
                gamma,
                balanced,
                cv_accuracy,
            },
        ))
    }

    /// The class of a feature vector.
    pub fn classify(&self, features: &[f32]) -> Class {
        let label = libsvm_rs::predict::predict(&self.model, &nodes(features));
        Class::from_label(label).unwrap_or(Class::Ok)
    }

    /// Reads a model in LIBSVM's text format; `what` names it in errors. The model must
    /// be a C-SVC whose labels are classes and whose support vectors use at most
    /// `features` features.
    pub fn read(
        reader: impl BufRead,
        what: &str,
        features: usize,
    ) -> Result<Classifier, ModelError> {
        let model =
            libsvm_rs::io::load_model_from_reader(reader).map_err(|source| ModelError::Svm {
                what: what.into(),
                source,
            })?;
        let invalid = |message: String| ModelError::Invalid {
            what: what.into(),
            message,
        };
        if model.param.svm_type != SvmType::CSvc {
            return Err(invalid("not a C-SVC model".into()));
        }
        if let Some(l) = model
            .label
            .iter()
            .find(|&&l| Class::from_label(l as f64).is_none())
        {
            return Err(invalid(format!("label {l} is not a class (1 to 5)")));
        }
        let widest = model
            .sv
            .iter()
            .flat_map(|v| v.iter().map(|n| n.index))
            .max()
            .unwrap_or(0);
        if widest as usize > features {
            return Err(invalid(format!(
                "uses feature {widest}; the cue has {features}"
            )));
        }
        Ok(Classifier { model })
    }

    pub fn load(path: &Path, features: usize) -> Result<Classifier, ModelError> {
        let what = path.display().to_string();
        let file = std::fs::File::open(path).map_err(|e| ModelError::Svm {
            what: what.clone(),
            source: e.into(),
        })?;
        Classifier::read(std::io::BufReader::new(file), &what, features)
    }

    /// Writes the model in LIBSVM's text format.
    pub fn write(&self, w: impl Write) -> Result<(), ModelError> {
        libsvm_rs::io::save_model_to_writer(w, &self.model).map_err(|source| ModelError::Svm {
            what: "writing".into(),
            source,
        })
    }

    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        let mut text = Vec::new();
        self.write(&mut text)?;
        std::fs::write(path, text).map_err(|e| ModelError::Svm {
            what: path.display().to_string(),
            source: e.into(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two features; the class is set by the first (dark to bright).
    fn samples() -> Vec<(Vec<f32>, Class)> {
        (0..100)
            .map(|i| {
                let x = i as f32 / 100.0;
                let class = Class::ALL[(x * 5.0) as usize];
                (vec![x, ((i * 37) % 11) as f32 / 11.0], class)
            })
            .collect()
    }

    #[test]
    fn a_model_round_trips_through_the_libsvm_format() {
        let (model, report) = Classifier::train(&samples()).unwrap();
        assert!(report.cv_accuracy > 0.8, "{report:?}");
        let mut text = Vec::new();
        model.write(&mut text).unwrap();
        let text = String::from_utf8(text).unwrap();
        assert!(
            text.starts_with("svm_type c_svc\nkernel_type rbf\n"),
            "{text}"
        );
        assert!(
            text.contains("nr_class 5\n") && text.contains("\nSV\n"),
            "{text}"
        );
        let back = Classifier::read(text.as_bytes(), "test", 2).unwrap();
        let mut again = Vec::new();
        back.write(&mut again).unwrap();
        assert_eq!(String::from_utf8(again).unwrap(), text);
        for (x, _) in samples() {
            assert_eq!(model.classify(&x), back.classify(&x));
        }
        assert_eq!(back.classify(&[0.02, 0.5]), Class::VeryBad);
        assert_eq!(back.classify(&[0.97, 0.5]), Class::VeryGood);
    }

    #[test]
    fn bad_models_and_bad_training_sets_are_named() {
        let e = Classifier::read("svm_type c_svc\nnonsense".as_bytes(), "m.model", 2).unwrap_err();
        assert!(e.to_string().contains("m.model"), "{e}");
        let (model, _) = Classifier::train(&samples()).unwrap();
        let mut text = Vec::new();
        model.write(&mut text).unwrap();
        let e = Classifier::read(&text[..], "narrow", 1).unwrap_err();
        assert!(e.to_string().contains("feature 2"), "{e}");
        let one_class: Vec<_> = samples().into_iter().map(|(x, _)| (x, Class::Ok)).collect();
        assert!(Classifier::train(&one_class).is_err());
        assert!(Classifier::train(&[]).is_err());
    }
}
