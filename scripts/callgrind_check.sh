#!/usr/bin/env bash
# Instruction-count regression check (issue #9). Counts the instructions per
# frame of detection and of a tracker step under callgrind, which counts the
# same on a busy machine as on an idle one, and fails when a case costs more
# than 10 % over the committed baseline (bench/callgrind-baseline.json).
#
#   scripts/callgrind_check.sh            check (builds the release binary)
#   scripts/callgrind_check.sh --bless    rewrite the baseline after a wanted change
#
# Collection is switched on only inside bench.rs's callgrind_frame and
# callgrind_step, so start-up, frame synthesis and rendering do not count.
# Under valgrind the CPU reports no AVX-512, so the AVX2 paths are counted.
set -euo pipefail
cd "$(dirname "$0")/.."
BLESS=0
[[ "${1:-}" == "--bless" ]] && BLESS=1
BIN=${BEADTRACK_BIN:-target/release/beadtrack}
BASELINE=bench/callgrind-baseline.json
TOLERANCE=${CALLGRIND_TOLERANCE:-0.10}
command -v valgrind >/dev/null || { echo "callgrind_check: valgrind is not installed (apt-get install valgrind)" >&2; exit 1; }
[[ -x "$BIN" ]] || cargo build --release --locked -p beadtrack-cli
# case:frames
CASES="general-320x256:12 straight-320x256:6 general-1280x1024:1 track-seq1a:20 acquire-seq1a:2 acquire-vga-640:1"
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
: > "$OUT/counts"
for entry in $CASES; do
    case=${entry%%:*}; n=${entry##*:}
    valgrind --tool=callgrind --callgrind-out-file="$OUT/cg.out" \
        --toggle-collect='*callgrind_frame*' --toggle-collect='*callgrind_step*' \
        "$BIN" bench --callgrind-case "$case" --n "$n" > "$OUT/frames" 2> "$OUT/log" || {
        echo "callgrind_check: $case failed:" >&2; tail -20 "$OUT/log" >&2; exit 1; }
    collected=$(grep -oP 'Collected : \K[0-9]+' "$OUT/log")
    frames=$(cat "$OUT/frames")
    echo "$case $collected $frames" >> "$OUT/counts"
done
python3 - "$OUT/counts" "$BASELINE" "$BLESS" "$TOLERANCE" <<'PY'
import json, sys
counts, baseline_path, bless, tol = sys.argv[1], sys.argv[2], sys.argv[3] == "1", float(sys.argv[4])
now = {}
for line in open(counts):
    case, collected, frames = line.split()
    now[case] = round(int(collected) / max(int(frames), 1))
if bless:
    json.dump({"instructions_per_frame": now, "tolerance": tol}, open(baseline_path, "w"), indent=1, sort_keys=True)
    print(f"callgrind_check: wrote {baseline_path}")
    for c, v in sorted(now.items()):
        print(f"  {c:<20} {v:>12,} instructions/frame")
    sys.exit(0)
base = json.load(open(baseline_path))["instructions_per_frame"]
worse = []
print(f"{'case':<20} {'baseline':>12} {'now':>12} {'ratio':>7}")
for c, v in sorted(now.items()):
    b = base.get(c)
    ratio = v / b if b else float("nan")
    print(f"{c:<20} {b if b else '-':>12} {v:>12} {ratio:>7.3f}")
    if b is None:
        worse.append(f"{c}: no baseline (run scripts/callgrind_check.sh --bless)")
    elif ratio > 1 + tol:
        worse.append(f"{c}: {ratio:.3f}x the baseline instructions per frame (limit {1 + tol:.2f}x)")
if worse:
    print("callgrind_check: FAILED\n  " + "\n  ".join(worse), file=sys.stderr)
    sys.exit(1)
print(f"callgrind_check: every case within {tol:.0%} of the baseline")
PY
