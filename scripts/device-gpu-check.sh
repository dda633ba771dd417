#!/usr/bin/env bash
# The GPU benches and parity tests on a borrowed GPU machine (the `device` tool), as one
# short run. The machine has no Rust: build here, carry the binaries.
#
#   here:   bash scripts/device-gpu-check.sh --prepare   # builds, strips, copies to .devbin/
#           (and bring the Vulkan loader into .gl/ as the device README says)
#   there:  run(command="bash scripts/device-gpu-check.sh", carry=[".devbin", ".gl"], timeout_s=540)
#
# Results land in $OUT: gpu.txt (card and driver), parity.txt, bench-{cpu,gpu}.json,
# criterion.txt. Record them in BENCHMARKS.md with the card's name.
set -uo pipefail
cd "$(dirname "$0")/.."

if [ "${1:-}" = --prepare ]; then
  set -e
  cargo build --release --bins --benches --tests
  mkdir -p .devbin
  grep -qx '/.devbin/' .git/info/exclude 2>/dev/null || echo '/.devbin/' >> .git/info/exclude
  cp target/release/cuetrack .devbin/
  for t in gpu_segment gpu_score gpu_cues gpu_tracker cues tracker cue_costs; do
    f=$(ls -t target/release/deps/"$t"-* | grep -v '\.d$' | head -1)
    cp "$f" .devbin/"$t"
  done
  strip .devbin/*
  du -sh .devbin
  exit 0
fi

out="${OUT:-/tmp/cuetrack-device}"
mkdir -p "$out"
if [ -d .gl ] && ! ldconfig -p | grep -q libvulkan.so.1; then
  for f in .gl/*.deb; do dpkg -x "$f" /; done
  ldconfig
fi
icd=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
[ -f "$icd" ] && export VK_DRIVER_FILES="$icd"
export CI=true WGPU_BACKEND=vulkan XDG_RUNTIME_DIR=/tmp
# The test binaries run `cuetrack` from the path they were built with.
here_bin="$(pwd)/.devbin/cuetrack"
built_bin="$(grep -ao '/[[:alnum:]/._+-]*/target/release/cuetrack' .devbin/gpu_tracker | head -1 || true)"
if [ -n "$built_bin" ] && [ ! -e "$built_bin" ]; then
  mkdir -p "$(dirname "$built_bin")" && ln -sf "$here_bin" "$built_bin"
fi

(nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv || true) | tee "$out/gpu.txt"
{
  .devbin/gpu_segment --nocapture
  .devbin/gpu_score --nocapture
  .devbin/gpu_cues --nocapture
  .devbin/gpu_tracker --nocapture --test-threads 1
  .devbin/cues --nocapture all_cues_same_tracks_on_both_backends
} 2>&1 | tee "$out/parity.txt"
.devbin/cuetrack bench --backend gpu --json > "$out/bench-gpu.json"
.devbin/cuetrack bench --backend cpu --json > "$out/bench-cpu.json"
.devbin/cuetrack bench --backend gpu --cues colour,edges,motion,flow --json > "$out/bench-gpu-all-cues.json"
.devbin/cue_costs --bench --warm-up-time 1 --measurement-time 2 '^cue-prepare/' 2>&1 \
  | grep -E '^cue-prepare|time:|thrpt:|skipped' | tee "$out/criterion-cues.txt"
.devbin/tracker --bench --warm-up-time 1 --measurement-time 2 '^(score|segment|step)/' 2>&1 \
  | grep -E '^(score|segment|step)|time:|thrpt:|runs on|SKIPPED' | tee "$out/criterion.txt"
