//! How the synthetic people look: clothing, skin and hair drawn from everyday palettes,
//! with optional stripes, look-alike pairs and a person dressed like the room.
//!
//! Colours are linear RGB in [0, 1].

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::synth::scenario::People;

/// Linear RGB clothing colours, a realistic everyday palette.
const SHIRTS: [[f64; 3]; 12] = [
    [0.06, 0.08, 0.20], // navy
    [0.04, 0.04, 0.04], // black
    [0.80, 0.80, 0.78], // white
    [0.35, 0.35, 0.36], // grey
    [0.55, 0.06, 0.05], // red
    [0.06, 0.22, 0.10], // dark green
    [0.55, 0.45, 0.30], // beige
    [0.35, 0.50, 0.70], // light blue
    [0.30, 0.05, 0.10], // maroon
    [0.65, 0.48, 0.08], // mustard
    [0.45, 0.20, 0.45], // purple
    [0.75, 0.35, 0.15], // orange
];
const TROUSERS: [[f64; 3]; 6] = [
    [0.10, 0.14, 0.28], // jeans
    [0.03, 0.03, 0.03], // black
    [0.45, 0.38, 0.24], // khaki
    [0.22, 0.22, 0.23], // grey
    [0.16, 0.10, 0.06], // brown
    [0.30, 0.36, 0.50], // light jeans
];
const SKIN: [[f64; 3]; 5] = [
    [0.78, 0.58, 0.46],
    [0.65, 0.45, 0.32],
    [0.48, 0.32, 0.22],
    [0.30, 0.19, 0.12],
    [0.85, 0.68, 0.58],
];
const HAIR: [[f64; 3]; 5] = [
    [0.03, 0.02, 0.02],
    [0.15, 0.08, 0.04],
    [0.55, 0.42, 0.20],
    [0.45, 0.44, 0.42],
    [0.30, 0.12, 0.05],
];

/// Horizontal stripes: every other band of `period_m` height is `rgb`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stripes {
    pub rgb: [f64; 3],
    pub period_m: f64,
}

/// How a person looks.
#[derive(Clone, Debug, PartialEq)]
pub struct Appearance {
    pub height_m: f64,
    /// Shoulder width relative to a nominal build.
    pub build: f64,
    pub shirt: [f64; 3],
    pub trousers: [f64; 3],
    pub skin: [f64; 3],
    pub hair: [f64; 3],
    pub shoes: [f64; 3],
    /// Short sleeves show skin on the forearms.
    pub short_sleeves: bool,
    /// Some shirts are striped in a second colour.
    pub shirt_stripes: Option<Stripes>,
}

/// Everyone's appearance, in cast order: `config.start_inside` residents, then visitors.
pub(super) fn dress_cast(
    rng: &mut ChaCha8Rng,
    config: &People,
    floor_rgb: [f64; 3],
    wall_rgb: [f64; 3],
) -> Vec<Appearance> {
    let total = (config.start_inside + config.visitors) as usize;
    let mut appearances: Vec<Appearance> = Vec::with_capacity(total);
    for i in 0..total {
        let mut a = random_appearance(rng, config);
        if config.similar_clothes && i % 2 == 1 {
            dress_like(rng, &mut a, &appearances[i - 1]);
        }
        if config.camouflage && i == 0 {
            a.trousers = jitter(rng, floor_rgb, 0.05);
            a.shirt = jitter(rng, wall_rgb, 0.05);
            a.shirt_stripes = None;
        }
        appearances.push(a);
    }
    appearances
}

/// One person's build and clothes, drawn from the palettes.
fn random_appearance(rng: &mut ChaCha8Rng, config: &People) -> Appearance {
    let shirt = SHIRTS[rng.random_range(0..SHIRTS.len())];
    let trousers = TROUSERS[rng.random_range(0..TROUSERS.len())];
    let mut a = Appearance {
        height_m: rng.random_range(config.height_m[0]..=config.height_m[1]),
        build: rng.random_range(0.9..1.12),
        shirt: jitter(rng, shirt, 0.1),
        trousers: jitter(rng, trousers, 0.1),
        skin: SKIN[rng.random_range(0..SKIN.len())],
        hair: HAIR[rng.random_range(0..HAIR.len())],
        shoes: jitter(rng, [0.08, 0.07, 0.07], 0.5),
        short_sleeves: rng.random_bool(0.4),
        shirt_stripes: None,
    };
    if rng.random_bool(0.3) {
        let second = SHIRTS[rng.random_range(0..SHIRTS.len())];
        a.shirt_stripes = Some(Stripes {
            rgb: jitter(rng, second, 0.1),
            period_m: rng.random_range(0.03..0.12),
        });
    }
    a
}

/// Dresses `a` like `twin`, up to a few percent.
fn dress_like(rng: &mut ChaCha8Rng, a: &mut Appearance, twin: &Appearance) {
    a.shirt = jitter(rng, twin.shirt, 0.04);
    a.trousers = jitter(rng, twin.trousers, 0.04);
    a.short_sleeves = twin.short_sleeves;
    a.shirt_stripes = twin.shirt_stripes;
}

/// `c` with each channel scaled by up to `amount` either way, kept in [0, 1].
fn jitter(rng: &mut ChaCha8Rng, c: [f64; 3], amount: f64) -> [f64; 3] {
    c.map(|v| (v * (1.0 + rng.random_range(-amount..amount))).clamp(0.0, 1.0))
}
