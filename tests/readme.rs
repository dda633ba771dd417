//! The README's batch quick start, run exactly as printed: every fenced `sh` block between
//! `<!-- readme-test: batch -->` and `<!-- readme-test: end -->`, with `cuetrack` replaced
//! by the binary under test, in a fresh temporary folder. Each command must succeed, and
//! every path it names with `--out` must exist afterwards.

use std::path::Path;
use std::process::Command;

const README: &str = include_str!("../README.md");
const START: &str = "<!-- readme-test: batch -->";
const END: &str = "<!-- readme-test: end -->";

/// The commands of the `sh` blocks between the markers: comments and blank lines left out,
/// lines ending in `\` joined with the next.
fn batch_commands(readme: &str) -> Vec<String> {
    let start = readme
        .find(START)
        .unwrap_or_else(|| panic!("README.md has no {START} marker"));
    let rest = &readme[start + START.len()..];
    let end = rest
        .find(END)
        .unwrap_or_else(|| panic!("README.md has no {END} after {START}"));
    let mut commands = Vec::new();
    let mut in_sh = false;
    let mut pending = String::new();
    for line in rest[..end].lines() {
        let trimmed = line.trim();
        if !in_sh {
            in_sh = trimmed == "```sh";
            continue;
        }
        if trimmed == "```" {
            in_sh = false;
            continue;
        }
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        match trimmed.strip_suffix('\\') {
            Some(head) => {
                pending.push_str(head.trim_end());
                pending.push(' ');
            }
            None => {
                pending.push_str(trimmed);
                commands.push(std::mem::take(&mut pending));
            }
        }
    }
    assert!(
        pending.is_empty(),
        "a continued line ends the block: {pending}"
    );
    commands
}

#[test]
fn readme_batch_commands_run_as_printed() {
    let commands = batch_commands(README);
    assert!(
        commands.len() >= 3,
        "expected synth, run and eval between the markers, found {commands:?}"
    );
    let dir = tempfile::tempdir().unwrap();
    for command in &commands {
        let words: Vec<&str> = command.split_whitespace().collect();
        assert_eq!(
            words[0], "cuetrack",
            "every batch command runs cuetrack (no shell syntax): {command}"
        );
        for word in &words[1..] {
            assert!(
                !word.contains(['|', '>', '<', '$', ';', '&', '"', '\'']),
                "the test runs commands without a shell: {command}"
            );
        }
        let out = Command::new(env!("CARGO_BIN_EXE_cuetrack"))
            .args(&words[1..])
            .current_dir(dir.path())
            .output()
            .expect("cuetrack runs");
        assert!(
            out.status.success(),
            "`{command}` failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        for pair in words.windows(2).filter(|w| w[0] == "--out") {
            let path = dir.path().join(pair[1]);
            assert!(
                path.exists(),
                "`{command}` did not write {}",
                Path::new(pair[1]).display()
            );
        }
        if words[1] == "eval" {
            let stdout = String::from_utf8_lossy(&out.stdout);
            assert!(stdout.contains("MOTA"), "eval prints MOTA: {stdout}");
        }
    }
}

#[test]
fn batch_block_is_found_and_joined() {
    let text = "x\n<!-- readme-test: batch -->\n```sh\n# c\ncuetrack a \\\n  --b c\n\ncuetrack d\n```\n```text\nnot this\n```\n<!-- readme-test: end -->\n```sh\ncuetrack e\n```\n";
    assert_eq!(batch_commands(text), ["cuetrack a --b c", "cuetrack d"]);
}
