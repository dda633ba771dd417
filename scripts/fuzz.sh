#!/usr/bin/env bash
# Coverage-guided fuzzing of every parser of outside input (fuzz/fuzz_targets/), with
# libFuzzer through cargo-fuzz on the stable toolchain (RUSTC_BOOTSTRAP=1 lets it pass its
# -Z flags; no sanitizer, since AddressSanitizer needs a nightly standard library: the
# targets look for panics, aborts, stack overflows and runaway allocations, which safe
# Rust turns into crashes anyway).
#
#   bash scripts/fuzz.sh 15                  every target for 15 s (CI's smoke run)
#   bash scripts/fuzz.sh --runs 10000000     every target for 10 million executions
#   bash scripts/fuzz.sh 60 rig_toml         one target
#
# Needs cargo-fuzz (cargo install cargo-fuzz). The corpus grows in fuzz/corpus/<target>
# (ignored by git) from the seeds in fuzz/seeds/<target>; a crash is saved under
# fuzz/artifacts/<target>/ and ends the run with a failure. Prints one line per target:
# its executions and their rate. Targets run side by side, one per core.
set -euo pipefail
cd "$(dirname "$0")/../fuzz"

limit=(-max_total_time="${1:-15}")
if [ "${1:-}" = "--runs" ]; then
  limit=(-runs="$2")
  shift
fi
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  mapfile -t targets < <(RUSTC_BOOTSTRAP=1 cargo fuzz list)
fi

export RUSTC_BOOTSTRAP=1
cargo fuzz build -s none -O

# One libFuzzer process per target, as many at a time as there are cores (each is
# single-threaded); the lines come out in the targets' order.
logs="$(mktemp -d)"
trap 'rm -rf "$logs"' EXIT
fuzz_one() {
  local t="$1"
  mkdir -p "corpus/$t"
  # -rss_limit_mb: an input that makes a parser allocate more than this is a crash.
  if cargo fuzz run -s none -O "$t" "corpus/$t" "seeds/$t" -- "${limit[@]}" \
      -rss_limit_mb=2048 -max_len=65536 -print_final_stats=1 >"$logs/$t.log" 2>&1; then
    echo ok >"$logs/$t.rc"
  else
    echo failed >"$logs/$t.rc"
  fi
}
jobs_max="$(nproc)"
for t in "${targets[@]}"; do
  while [ "$(jobs -rp | wc -l)" -ge "$jobs_max" ]; do wait -n || true; done
  fuzz_one "$t" &
done
wait
failed=0
for t in "${targets[@]}"; do
  log="$logs/$t.log"
  if [ "$(cat "$logs/$t.rc")" != ok ]; then
    tail -40 "$log"
    echo "fuzz $t: FAILED (crash saved under fuzz/artifacts/$t/)"
    failed=1
    continue
  fi
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$')
  rate=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | grep -o '[0-9]*$')
  echo "fuzz $t: $runs executions, $rate/s, no crash"
done
exit "$failed"
