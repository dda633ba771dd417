//! Frame sources under faults: frames missing from one camera's folder, and what the
//! source says about them.

mod common;

use cuetrack::rig::Rig;

#[test]
fn a_frame_missing_from_one_folder_drops_that_camera_from_that_set_only() {
    let (_dir, scene) = common::synth("pair-crossing", 5, 5);
    let rig = Rig::load(&scene.join("rig.toml")).unwrap();
    let camera = rig.cameras()[0].name().to_owned();
    let folder = scene.join("frames").join(&camera);
    std::fs::remove_file(folder.join("000002.png")).unwrap();
    let mut source = cuetrack::source::open(&scene, &rig).unwrap();
    assert_eq!(source.len_hint(), Some(5));
    let mut sets = Vec::new();
    while let Some(set) = source.next_set().unwrap() {
        sets.push(set);
    }
    assert_eq!(
        sets.iter().map(|s| s.index).collect::<Vec<_>>(),
        [0, 1, 2, 3, 4]
    );
    assert!(
        sets[2].images[0].is_none(),
        "frame 2 of {camera} is missing"
    );
    assert!(sets[2].images[1].is_some());
    for i in [3usize, 4] {
        let on_disk = image::open(folder.join(format!("{i:06}.png")))
            .unwrap()
            .into_rgb8();
        assert_eq!(
            sets[i].images[0].as_ref(),
            Some(&on_disk),
            "frame set {i} must hold {camera}'s frame {i}, not the next one"
        );
    }
}
