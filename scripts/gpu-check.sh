#!/usr/bin/env bash
# The GPU parity tests and the GPU benches on whatever adapter this machine has, as one
# run. Prints the adapter wgpu picked; writes every result under OUT_DIR.
#
#   bash scripts/gpu-check.sh [OUT_DIR]          # default: target/gpu-check
#
# Under CI=true (set here) a missing adapter, or one that is not Vulkan, fails the GPU
# tests instead of skipping them. WGPU_ADAPTER_NAME (a substring of the adapter's name)
# picks one adapter where there are several. Results: adapter.txt, parity.txt,
# bench-{cpu,gpu,gpu-all-cues}.json, criterion-cues.txt, criterion.txt. Record them in
# docs/BENCHMARKS.md with the adapter's name and the machine.
set -uo pipefail
cd "$(dirname "$0")/.."

out="${1:-target/gpu-check}"
mkdir -p "$out"
export CI=true WGPU_BACKEND="${WGPU_BACKEND:-vulkan}"

cargo build --release --bins --tests --benches || exit 1
bin=target/release/cuetrack

# The adapter, as the GPU context logs it at start (name, backend, device type, driver).
RUST_LOG=info "$bin" bench --backend gpu --iterations 1 2>&1 >/dev/null \
  | grep -m1 'GPU adapter' | tee "$out/adapter.txt"
[ -s "$out/adapter.txt" ] || echo "no GPU adapter found" | tee "$out/adapter.txt"

{
  cargo test --release --test gpu_segment -- --nocapture
  cargo test --release --test gpu_score -- --nocapture
  cargo test --release --test gpu_cues -- --nocapture
  cargo test --release --test gpu_tracker -- --nocapture --test-threads 1
  cargo test --release --test cues -- --nocapture all_cues_same_tracks_on_both_backends
} 2>&1 | tee "$out/parity.txt"

"$bin" bench --backend gpu --json > "$out/bench-gpu.json"
"$bin" bench --backend cpu --json > "$out/bench-cpu.json"
"$bin" bench --backend gpu --cues colour,edges,motion,flow --json > "$out/bench-gpu-all-cues.json"
cargo bench --bench cue_costs -- --warm-up-time 1 --measurement-time 2 '^cue-prepare/' 2>&1 \
  | grep -E '^cue-prepare|time:|thrpt:|skipped' | tee "$out/criterion-cues.txt"
cargo bench --bench tracker -- --warm-up-time 1 --measurement-time 2 '^(score|segment|step)/' 2>&1 \
  | grep -E '^(score|segment|step)|time:|thrpt:|runs on|SKIPPED' | tee "$out/criterion.txt"
echo "results in $out"
