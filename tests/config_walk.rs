//! Every number of the tracker's config, set to NaN, inf, -inf, -1 and 0 in turn: `run`
//! either refuses the config, naming the field, or tracks a standard scene about as well
//! as the defaults do. No value may blind the tracker and exit 0.

mod common;

use common::{cuetrack, metrics, run_args, s, strs, synth};

/// The values each number is set to.
const VALUES: [&str; 5] = ["nan", "inf", "-inf", "-1", "0"];

/// An accepted value may cost this much MOTA against the defaults, no more.
const MOTA_SLACK: f64 = 0.15;

/// Every number of `table`: its dotted path (`detect.min_occupancy`, `motion_sigma_m[2]`)
/// and where it sits.
fn numbers(table: &toml::Table, out: &mut Vec<Vec<Step>>, at: &mut Vec<Step>) {
    for (key, value) in table {
        at.push(Step::Key(key.clone()));
        match value {
            toml::Value::Table(inner) => numbers(inner, out, at),
            toml::Value::Array(items) => {
                for (i, item) in items.iter().enumerate() {
                    if item.is_float() || item.is_integer() {
                        at.push(Step::Index(i));
                        out.push(at.clone());
                        at.pop();
                    }
                }
            }
            toml::Value::Float(_) | toml::Value::Integer(_) => out.push(at.clone()),
            _ => {}
        }
        at.pop();
    }
}

#[derive(Clone)]
enum Step {
    Key(String),
    Index(usize),
}

fn dotted(path: &[Step]) -> String {
    let mut text = String::new();
    for step in path {
        match step {
            Step::Key(k) if text.is_empty() => text.push_str(k),
            Step::Key(k) => text.push_str(&format!(".{k}")),
            Step::Index(i) => text.push_str(&format!("[{i}]")),
        }
    }
    text
}

/// The printed config with the number at `path` replaced by the TOML literal `value`.
fn with_value(config: &toml::Table, path: &[Step], value: &str) -> String {
    const MARK: &str = "__the_value__";
    let mut table = toml::Value::Table(config.clone());
    let mut at = &mut table;
    for step in path {
        at = match step {
            Step::Key(k) => at.get_mut(k.as_str()).unwrap(),
            Step::Index(i) => at.get_mut(*i).unwrap(),
        };
    }
    *at = toml::Value::String(MARK.into());
    toml::to_string(&table)
        .unwrap()
        .replace(&format!("\"{MARK}\""), value)
}

#[test]
fn no_number_of_the_config_blinds_the_tracker() {
    let printed = common::ok(&["run", "--print-config"]);
    let config: toml::Table = toml::from_str(&printed).unwrap();
    let mut paths = Vec::new();
    numbers(&config, &mut paths, &mut Vec::new());
    assert!(paths.len() > 60, "only {} numbers printed", paths.len());

    let (dir, scene) = synth("pair-crossing", 5, 40);
    let track = |config_file: Option<&std::path::Path>| {
        let out = dir.path().join("tracks.csv");
        let mut args = run_args(
            &scene,
            &scene.join("rig.toml"),
            &scene.join("background"),
            &out,
        );
        if let Some(file) = config_file {
            args.extend(["--config".to_string(), s(file).to_string()]);
        }
        let output = cuetrack(&strs(&args));
        (output, out)
    };
    let (output, out) = track(None);
    assert!(output.status.success());
    let baseline = metrics(&scene, &out)["mota"].as_f64().unwrap();
    eprintln!("defaults: MOTA {baseline:.3}");

    let file = dir.path().join("walk.toml");
    let mut failures = Vec::new();
    let (mut refused, mut tracked) = (0, 0);
    for path in &paths {
        let name = dotted(path);
        let Some(Step::Key(last)) = path.iter().rev().find(|s| matches!(s, Step::Key(_))) else {
            unreachable!()
        };
        for value in VALUES {
            std::fs::write(&file, with_value(&config, path, value)).unwrap();
            // Refused configs are refused before any scene is read: check those quickly.
            let output = cuetrack(&["run", "--print-config", "--config", s(&file)]);
            let stderr = String::from_utf8_lossy(&output.stderr);
            if !output.status.success() {
                refused += 1;
                if !stderr.contains(last.as_str()) {
                    failures.push(format!(
                        "{name} = {value}: refused without naming it: {stderr}"
                    ));
                }
                continue;
            }
            let (output, out) = track(Some(&file));
            if !output.status.success() {
                let stderr = String::from_utf8_lossy(&output.stderr);
                failures.push(format!(
                    "{name} = {value}: printed, but run failed: {stderr}"
                ));
                continue;
            }
            tracked += 1;
            let mota = metrics(&scene, &out)["mota"].as_f64().unwrap();
            eprintln!("{name} = {value}: accepted, MOTA {mota:.3}");
            if mota < baseline - MOTA_SLACK {
                failures.push(format!(
                    "{name} = {value}: accepted, and MOTA fell to {mota:.3} (defaults {baseline:.3})"
                ));
            }
        }
    }
    eprintln!(
        "{} numbers: {refused} values refused, {tracked} tracked",
        paths.len()
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
