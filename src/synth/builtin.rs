//! The built-in scenarios: `cuetrack synth --list`.
//!
//! The people scenarios have steady light with sensor noise; the lighting scenarios put a
//! lighting timeline over the four-person scene.

use super::scenario::{
    CameraEvent, Cameras, LightEvent, Lighting, People, Scenario, Scene, SceneChange,
    default_background_frames, default_fps, default_frames, default_height, default_pause,
    default_pause_probability, default_rig, default_speed, default_stand, default_visitor_interval,
};

/// Name and one-line description of each built-in scenario.
pub const BUILTIN: [(&str, &str); 21] = [
    (
        "single",
        "one person walking between waypoints, pausing and turning",
    ),
    (
        "pair-crossing",
        "two people whose paths cross in the middle, occluding each other",
    ),
    (
        "four-people",
        "four people, two of them walking side by side",
    ),
    ("crowd-8", "eight people, some entering and leaving"),
    (
        "similar-clothes",
        "four people in two pairs of near-identical clothes, one in floor colours",
    ),
    (
        "enter-leave",
        "people entering and leaving through the area's edges at staggered times",
    ),
    (
        "lights-dim",
        "four people; the light dims to 35% and back, with a white-balance shift",
    ),
    (
        "lights-out",
        "four people; the light drops to 20%, the cameras' auto-gain reacts, then back",
    ),
    (
        "flicker",
        "four people under flickering light with bright specular spots",
    ),
    (
        "exposure-jump",
        "four people; one camera's auto-exposure jumps to 1.8x and back, the others stay",
    ),
    (
        "warm-light",
        "four people; the colour temperature drifts to 2900 K, the level stays",
    ),
    (
        "dim-for-good",
        "four people; the light dims to 30% and stays there",
    ),
    (
        "blackout",
        "four people; a short blackout, then half the light with the auto-gain reacting",
    ),
    (
        "desk-lamp",
        "four people; a warm desk lamp lights one corner from 2 s to 8 s, a second one from 5 s",
    ),
    (
        "window-sun",
        "four people; sunlight through a window lays a drifting patch on the floor, clouds pass",
    ),
    (
        "furniture",
        "four people; a box is put down in the area, a clutter object carried in, another taken away",
    ),
    (
        "knocked-camera",
        "four people; at 5 s the south-east camera is knocked 2 degrees aside and 1 down, and stays",
    ),
    (
        "lens-trouble",
        "four people; one camera defocused (2-8 s), the low sun in another (4-10 s), a third smudged (6-11 s)",
    ),
    (
        "hall-crowd-25",
        "hall16: 25 people, doors, pairs and threes, crossings, people standing",
    ),
    (
        "hall-crowd-50",
        "hall16: 50 people, doors, pairs and threes, crossings, people standing",
    ),
    (
        "hall-crowd-100",
        "hall16: 100 people, doors, pairs and threes, crossings, people standing",
    ),
];

impl People {
    fn residents(n: u32) -> People {
        People {
            start_inside: n,
            visitors: 0,
            visitor_interval_s: default_visitor_interval(),
            residents_leave: false,
            side_by_side_pairs: 0,
            crossing: false,
            similar_clothes: false,
            camouflage: false,
            speed_m_s: default_speed(),
            height_m: default_height(),
            pause_probability: default_pause_probability(),
            pause_s: default_pause(),
            doors: 0,
            groups_of_three: 0,
            crossing_pairs: 0,
            standers: 0,
            stand_s: default_stand(),
        }
    }
}

/// A hall crowd of `n` people on the hall16 rig: a fifth of them come in through the four
/// doors over the first six seconds, and people leave through them; a fifth walk in pairs
/// and some in threes, some pairs cross, a tenth stand still for long spells.
pub fn hall_crowd(name: &str, n: u32) -> Scenario {
    let visitors = n / 5;
    Scenario {
        name: name.to_owned(),
        seed: None,
        rig: "builtin:hall16".into(),
        fps: default_fps(),
        frames: HALL_FRAMES,
        background_frames: 20,
        people: People {
            visitors,
            visitor_interval_s: 6.0 / visitors.max(1) as f64,
            residents_leave: true,
            side_by_side_pairs: n / 10,
            groups_of_three: n / 25,
            crossing_pairs: n / 25,
            standers: n / 10,
            doors: 4,
            ..People::residents(n - visitors)
        },
        scene: Scene {
            wall_height_m: 5.0,
            clutter_objects: 12,
            ..Scene::default()
        },
        lighting: Lighting::default(),
        cameras: Cameras::default(),
    }
}

/// Frame sets in a hall scenario: 8 s at 25 fps.
const HALL_FRAMES: u32 = 200;

impl Scenario {
    /// A built-in scenario by name.
    pub fn builtin(name: &str) -> Option<Scenario> {
        let base = |people: People| Scenario {
            name: name.to_owned(),
            seed: None,
            rig: default_rig(),
            fps: default_fps(),
            frames: default_frames(),
            background_frames: default_background_frames(),
            people,
            scene: Scene::default(),
            lighting: Lighting::default(),
            cameras: Cameras::default(),
        };
        if let Some(n) = hall_crowd_size(name) {
            return Some(hall_crowd(name, n));
        }
        if let Some(people) = people_scenario(name) {
            return Some(base(people));
        }
        if let Some(events) = camera_troubles(name) {
            let mut scenario = base(four_people());
            scenario.cameras.events = events;
            return Some(scenario);
        }
        if let Some(changes) = scene_changes(name) {
            let mut scenario = base(four_people());
            scenario.scene.changes = changes;
            return Some(scenario);
        }
        let lighting = lighting_scenario(name)?;
        Some(Scenario {
            lighting,
            ..base(four_people())
        })
    }
}

/// The lamps and windows of a built-in local-light scenario.
fn local_lighting(name: &str) -> Option<Lighting> {
    let lighting = match name {
        "desk-lamp" => Lighting {
            events: vec![
                LightEvent::Lamp {
                    start_s: 2.0,
                    end_s: Some(8.0),
                    position_m: [1.8, -1.6, 2.4],
                    radius_m: 1.4,
                    level: 0.9,
                    rgb: [1.0, 0.86, 0.66],
                    ramp_s: 0.3,
                },
                LightEvent::Lamp {
                    start_s: 5.0,
                    end_s: None,
                    position_m: [-2.2, 2.1, 2.3],
                    radius_m: 1.2,
                    level: 0.7,
                    rgb: [1.0, 1.0, 1.0],
                    ramp_s: 0.0,
                },
            ],
            ..Lighting::default()
        },
        "window-sun" => Lighting {
            events: vec![LightEvent::Window {
                start_s: 0.5,
                end_s: None,
                corners_m: [[-2.8, -0.6], [-1.2, -0.6], [-0.8, 1.4], [-2.4, 1.4]],
                drift_m_s: [0.15, -0.02],
                level: 1.2,
                clouds_hz: 0.3,
            }],
            ..Lighting::default()
        },
        _ => return None,
    };
    Some(lighting)
}

/// The furniture changes of a built-in scene-change scenario: objects 0-4 are the clutter,
/// 5 the first placed box.
fn scene_changes(name: &str) -> Option<Vec<SceneChange>> {
    match name {
        "furniture" => Some(vec![
            SceneChange::Place {
                at_s: 2.0,
                position_m: [1.4, 1.3],
                size_m: [0.6, 0.45, 0.8],
                rgb: [0.18, 0.28, 0.55],
            },
            SceneChange::Move {
                at_s: 4.0,
                object: 2,
                to_m: [-1.6, -1.2],
            },
            SceneChange::Remove {
                at_s: 6.0,
                object: 4,
            },
            SceneChange::Move {
                at_s: 8.0,
                object: 5,
                to_m: [0.6, 2.0],
            },
        ]),
        _ => None,
    }
}

/// The camera events of a built-in camera-trouble scenario (cameras of ceiling4).
fn camera_troubles(name: &str) -> Option<Vec<CameraEvent>> {
    match name {
        "knocked-camera" => Some(vec![CameraEvent::Bump {
            camera: "south-east".into(),
            at_s: 5.0,
            rotation_deg: [2.0, -1.0, 0.0],
            translation_m: [0.0; 3],
        }]),
        "lens-trouble" => Some(vec![
            CameraEvent::Blur {
                camera: "north-west".into(),
                start_s: 2.0,
                end_s: 8.0,
                sigma_px: 3.5,
            },
            CameraEvent::Glare {
                camera: "north-east".into(),
                start_s: 4.0,
                end_s: 10.0,
                centre_px: [520.0, 150.0],
                radius_px: 220.0,
                level: 1.6,
            },
            CameraEvent::Haze {
                camera: "south-west".into(),
                start_s: 6.0,
                end_s: 11.0,
                amount: 0.55,
            },
        ]),
        _ => None,
    }
}

/// The number of people in a built-in hall crowd.
fn hall_crowd_size(name: &str) -> Option<u32> {
    match name {
        "hall-crowd-25" => Some(25),
        "hall-crowd-50" => Some(50),
        "hall-crowd-100" => Some(100),
        _ => None,
    }
}

/// The four people of the lighting scenarios: a side-by-side pair, one person dressed in
/// the room's colours.
fn four_people() -> People {
    People {
        side_by_side_pairs: 1,
        camouflage: true,
        ..People::residents(4)
    }
}

/// The people of a built-in people scenario (steady light).
fn people_scenario(name: &str) -> Option<People> {
    let people = match name {
        "single" => People::residents(1),
        "pair-crossing" => People {
            crossing: true,
            ..People::residents(2)
        },
        "four-people" => four_people(),
        "crowd-8" => People {
            visitors: 2,
            visitor_interval_s: 4.0,
            side_by_side_pairs: 1,
            ..People::residents(6)
        },
        "similar-clothes" => People {
            similar_clothes: true,
            camouflage: true,
            crossing: true,
            ..People::residents(4)
        },
        "enter-leave" => People {
            visitors: 4,
            visitor_interval_s: 2.5,
            residents_leave: true,
            ..People::residents(1)
        },
        _ => return None,
    };
    Some(people)
}

/// The lighting of a built-in lighting scenario.
fn lighting_scenario(name: &str) -> Option<Lighting> {
    lighting_over_the_sequence(name)
        .or_else(|| lighting_in_seconds(name))
        .or_else(|| local_lighting(name))
}

/// Lighting timelines placed as fractions of the default sequence length.
fn lighting_over_the_sequence(name: &str) -> Option<Lighting> {
    let seconds = default_frames() as f64 / default_fps();
    let lighting = match name {
        "lights-dim" => Lighting {
            events: vec![
                LightEvent::Ramp {
                    start_s: 0.2 * seconds,
                    end_s: 0.5 * seconds,
                    from: 1.0,
                    to: 0.35,
                },
                LightEvent::WhiteBalance {
                    start_s: 0.3 * seconds,
                    end_s: 0.6 * seconds,
                    to_k: 3200.0,
                },
                LightEvent::Ramp {
                    start_s: 0.65 * seconds,
                    end_s: 0.9 * seconds,
                    from: 0.35,
                    to: 1.0,
                },
            ],
            ..Lighting::default()
        },
        "lights-out" => {
            let (off, on) = (0.4 * seconds, 0.7 * seconds);
            Lighting {
                events: vec![
                    LightEvent::Step {
                        start_s: off,
                        end_s: on,
                        level: 0.2,
                    },
                    LightEvent::Gain {
                        start_s: off + 0.2,
                        end_s: off + 1.2,
                        from: 1.0,
                        to: 2.5,
                        camera: None,
                    },
                    LightEvent::Gain {
                        start_s: on + 0.2,
                        end_s: on + 1.2,
                        from: 2.5,
                        to: 1.0,
                        camera: None,
                    },
                ],
                ..Lighting::default()
            }
        }
        "flicker" => Lighting {
            specular_spots: 5,
            specular_strength: 0.6,
            events: vec![LightEvent::Flicker {
                start_s: 0.15 * seconds,
                end_s: 0.85 * seconds,
                depth: 0.45,
                rate_hz: 8.0,
            }],
            ..Lighting::default()
        },
        _ => return None,
    };
    Some(lighting)
}

/// Lighting timelines at fixed times, within the first 8 s (200 frame sets at 25 fps).
fn lighting_in_seconds(name: &str) -> Option<Lighting> {
    let lighting = match name {
        "exposure-jump" => {
            let (up, down) = (2.5, 5.5);
            Lighting {
                events: vec![
                    LightEvent::Gain {
                        start_s: up,
                        end_s: up + 0.12,
                        from: 1.0,
                        to: 1.8,
                        camera: Some("north-west".into()),
                    },
                    LightEvent::Gain {
                        start_s: down,
                        end_s: down + 0.12,
                        from: 1.8,
                        to: 1.0,
                        camera: Some("north-west".into()),
                    },
                ],
                ..Lighting::default()
            }
        }
        "warm-light" => Lighting {
            events: vec![LightEvent::WhiteBalance {
                start_s: 2.0,
                end_s: 4.5,
                to_k: 2900.0,
            }],
            ..Lighting::default()
        },
        "dim-for-good" => Lighting {
            events: vec![LightEvent::Ramp {
                start_s: 2.0,
                end_s: 3.5,
                from: 1.0,
                to: 0.3,
            }],
            ..Lighting::default()
        },
        "blackout" => {
            let (off, on) = (3.0, 3.5);
            Lighting {
                events: vec![
                    LightEvent::Step {
                        start_s: off,
                        end_s: on,
                        level: 0.03,
                    },
                    LightEvent::Step {
                        start_s: on,
                        end_s: 1e6,
                        level: 0.5,
                    },
                    LightEvent::Gain {
                        start_s: on + 0.3,
                        end_s: on + 1.5,
                        from: 1.0,
                        to: 1.8,
                        camera: None,
                    },
                ],
                ..Lighting::default()
            }
        }
        _ => return None,
    };
    Some(lighting)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_exists_validates_and_round_trips() {
        for (name, _) in BUILTIN {
            let s = Scenario::builtin(name).unwrap();
            s.validate().unwrap();
            let text = toml::to_string(&s).unwrap();
            let back: Scenario = toml::from_str(&text).unwrap();
            assert_eq!(back, s);
        }
        assert!(Scenario::builtin("nope").is_none());
    }
}
