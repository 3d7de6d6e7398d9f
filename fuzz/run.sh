#!/usr/bin/env bash
# Fuzzes each target for 10^6 executions or 10 minutes, whichever comes
# first, then minimises its corpus into fuzz/corpus/<target> (committed, and
# replayed by `cargo test`: crates/beadtrack-cli/tests/fuzz_corpora.rs).
# Usage: fuzz/run.sh [target...]   (default: all but mat73)
# Needs cargo-fuzz; RUSTC_BOOTSTRAP lets the pinned stable toolchain build it.
set -euo pipefail
cd "$(dirname "$0")"
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(egm rsi rapid config annotations detect frame recording)
RUSTC_BOOTSTRAP=1 cargo fuzz build -O -a -s none
bin=target/x86_64-unknown-linux-gnu/release
for t in "${targets[@]}"; do
  mkdir -p "work/$t" "corpus/$t" "seeds/$t"
  cp -n "corpus/$t"/* "work/$t"/ 2>/dev/null || true
  start=$(date +%s)
  "$bin/$t" "work/$t" "seeds/$t" -artifact_prefix="work/$t-" -runs=1000000 -max_total_time=600 -max_len=65536 \
    -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 > "work/$t.log" 2>&1 || {
    echo "$t: FAILED, see fuzz/work/$t.log"; tail -30 "work/$t.log"; exit 1; }
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "work/$t.log" | grep -o '[0-9]*$')
  rm -rf "corpus/$t.new" && mkdir "corpus/$t.new"
  # The committed corpus keeps inputs of up to 16 kB (8 kB for recordings:
  # whole files would make it tens of MB), plus the seeds (fuzz-found inputs).
  max=16384; [ "$t" = recording ] && max=8192
  "$bin/$t" -merge=1 -max_len=$max "corpus/$t.new" "work/$t" > "work/$t.merge.log" 2>&1
  cp "seeds/$t"/* "corpus/$t.new"/ 2>/dev/null || true
  rm -rf "corpus/$t" && mv "corpus/$t.new" "corpus/$t"
  echo "$(date -u +%F) $t: $runs runs in $(( $(date +%s) - start )) s, 0 crashes; corpus $(ls "corpus/$t" | wc -l) files, $(du -sk "corpus/$t" | cut -f1) KB" | tee -a runs.log
done
