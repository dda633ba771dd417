//! Changes to the room's furniture while a sequence runs: objects put down, taken away
//! and carried elsewhere, and the check that each names an object that is there.

use serde::{Deserialize, Serialize};

/// A change to the room's furniture at `at_s` seconds from the first frame. Objects are
/// numbered from 0: the scene's clutter objects first, then the placed ones in the order
/// of the list.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SceneChange {
    /// A box of `size_m` (x, y, height) is put down centred on `position_m`, and stays.
    Place {
        at_s: f64,
        #[serde(deserialize_with = "crate::params::exact")]
        position_m: [f64; 2],
        #[serde(deserialize_with = "crate::params::exact")]
        size_m: [f64; 3],
        #[serde(deserialize_with = "crate::params::exact")]
        rgb: [f64; 3],
    },
    /// Object `object` is taken away.
    Remove { at_s: f64, object: usize },
    /// Object `object` is carried so that its centre is at `to_m`.
    Move {
        at_s: f64,
        object: usize,
        #[serde(deserialize_with = "crate::params::exact")]
        to_m: [f64; 2],
    },
}

impl SceneChange {
    pub fn at_s(&self) -> f64 {
        match *self {
            SceneChange::Place { at_s, .. }
            | SceneChange::Remove { at_s, .. }
            | SceneChange::Move { at_s, .. } => at_s,
        }
    }

    /// The values a hand-written file could get wrong, on their own.
    pub(super) fn validate(&self) -> Result<(), String> {
        let at = self.at_s();
        if !(at.is_finite() && at >= 0.0) {
            return Err(format!("at_s must be a time from 0 on, not {at}"));
        }
        let far = |p: &[f64; 2]| p.iter().any(|v| !v.is_finite() || v.abs() > 1000.0);
        match self {
            SceneChange::Place {
                position_m,
                size_m,
                rgb,
                ..
            } => {
                if far(position_m) {
                    return Err("place: position_m must be finite, within 1000 m".into());
                }
                if !size_m
                    .iter()
                    .all(|v| v.is_finite() && (0.05..=5.0).contains(v))
                {
                    return Err("place: size_m must be within [0.05, 5] m each".into());
                }
                if !rgb.iter().all(|c| (0.0..=1.0).contains(c)) {
                    return Err("place: rgb must be within [0, 1]".into());
                }
                Ok(())
            }
            SceneChange::Move { to_m, .. } if far(to_m) => {
                Err("move: to_m must be finite, within 1000 m".into())
            }
            _ => Ok(()),
        }
    }
}

/// Which of `changes` first names an object not in the room at its time (the room starts
/// with `clutter` objects): its index and why.
pub fn check_objects(changes: &[SceneChange], clutter: usize) -> Result<(), (usize, String)> {
    let placed_at: Vec<f64> = changes
        .iter()
        .filter(|c| matches!(c, SceneChange::Place { .. }))
        .map(SceneChange::at_s)
        .collect();
    let mut order: Vec<usize> = (0..changes.len()).collect();
    order.sort_by(|a, b| changes[*a].at_s().total_cmp(&changes[*b].at_s()));
    let mut removed_at: Vec<Option<f64>> = vec![None; clutter + placed_at.len()];
    for i in order {
        let (object, at) = match changes[i] {
            SceneChange::Remove { object, at_s } | SceneChange::Move { object, at_s, .. } => {
                (object, at_s)
            }
            SceneChange::Place { .. } => continue,
        };
        if object >= removed_at.len() {
            return Err((
                i,
                format!(
                    "object {object}: the room has {clutter} clutter objects and {} placed ones",
                    placed_at.len()
                ),
            ));
        }
        let there = object < clutter || placed_at[object - clutter] <= at;
        if !there || removed_at[object].is_some() {
            return Err((i, format!("object {object} is not in the room at {at} s")));
        }
        if matches!(changes[i], SceneChange::Remove { .. }) {
            removed_at[object] = Some(at);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::synth::scenario::tests::{load_text, two_tables};

    const PLACE: &str = "kind = \"place\"\nat_s = 3.0\nposition_m = [1.4, 1.3]\nsize_m = [0.6, 0.45, 0.8]\nrgb = [0.2, 0.3, 0.5]\n";

    #[test]
    fn a_bad_scene_change_names_its_line() {
        let changes = |second: &str| load_text(&two_tables("[[scene.changes]]", PLACE, second));
        // Object 5 is the placed one (after the 5 clutter objects).
        let good = changes("kind = \"move\"\nat_s = 4.0\nobject = 5\nto_m = [0.0, 0.0]\n").unwrap();
        assert_eq!(good.scene.changes.len(), 2);
        for (bad, why) in [
            (
                "kind = \"remove\"\nat_s = 2.0\nobject = 5\n",
                "not in the room at 2 s",
            ),
            (
                "kind = \"remove\"\nat_s = 4.0\nobject = 6\n",
                "5 clutter objects and 1 placed",
            ),
            (
                "kind = \"move\"\nat_s = -1.0\nobject = 0\nto_m = [0.0, 0.0]\n",
                "at_s",
            ),
            (&PLACE.replace("[0.6, 0.45", "[0.0, 0.45"), "size_m"),
        ] {
            let err = changes(bad).unwrap_err();
            assert!(err.contains("line 12") && err.contains(why), "{err}");
        }
        let err = changes("kind = \"paint\"\nat_s = 1.0\n").unwrap_err();
        assert!(err.contains("line 13") && err.contains("paint"), "{err}");
        // A second removal of the same object.
        let twice = "kind = \"remove\"\nat_s = 4.0\nobject = 0\n\n[[scene.changes]]\nkind = \"remove\"\nat_s = 5.0\nobject = 0\n";
        let err = changes(twice).unwrap_err();
        assert!(err.contains("line 17") && err.contains("object 0"), "{err}");
    }
}
