#!/usr/bin/env bash
# The bead map's accuracy against the simulator's truth (issue #12): tracks
# every thesis plate (seq1a..seq4) and the map scenarios (scenarios/map:
# placed gaps, a robot reporting its pose 0.3 mm off), maps each run, and
# prints one table row per plate from the map's bead.json / mosaic.json.
#   scripts/map-accuracy.sh [BEADTRACK] [OUT_DIR]
set -euo pipefail
bt=${1:-target/release/beadtrack}
out=${2:-target/map-accuracy}
[ -x "$bt" ] || { echo "no beadtrack binary at $bt: cargo build --release -p beadtrack-cli" >&2; exit 2; }
mkdir -p "$out"
runs=()
for s in seq1a seq1b seq1c seq2a seq2b seq2c seq3 seq4; do
  rm -rf "${out:?}/$s"; "$bt" track -q --scenario "$s" --out "$out/$s" >/dev/null
  runs+=("$s")
done
for f in scenarios/map/*.toml; do
  s=$(basename "$f" .toml)
  rm -rf "${out:?}/$s"; "$bt" track -q --scenario-file "$f" --out "$out/$s" >/dev/null
  runs+=("$s")
done
for s in "${runs[@]}"; do
  "$bt" map "$out/$s" --json >/dev/null
done
python3 - "$out" "${runs[@]}" <<'PY'
import json, sys
out, runs = sys.argv[1], sys.argv[2:]
f = lambda v, d=3: "-" if v is None else f"{v:.{d}f}"
print("| plate | frames (registered) | centreline RMS mm | width RMS mm | placement RMS mm (logged) | flags | gaps found (3 mm+) | gap flags right |")
print("| --- | --- | --- | --- | --- | --- | --- | --- |")
rows = {}
for s in runs:
    m = json.load(open(f"{out}/{s}/map/mosaic.json"))
    b = json.load(open(f"{out}/{s}/map/bead.json"))
    t = b["truth"] or {}
    r, g = t.get("registration", {}), t.get("gaps", {})
    pct = lambda v: "-" if v is None else f"{100 * v:.0f} %"
    print(f"| {s} | {m['frames']} ({m['frames_registered']}) | {f(t.get('centreline_rms_mm'))} | {f(t.get('width_rms_mm'))} "
          f"| {f(r.get('placed_rms_mm'))} ({f(r.get('logged_pose_rms_mm'))}) | {len(b['flags'])} | {pct(g.get('recall_3mm'))} | {pct(g.get('precision'))} |")
    rows[s] = {"mosaic": {k: m[k] for k in ("frames", "frames_registered")}, "truth": t, "flags": b["flags"]}
json.dump(rows, open(f"{out}/accuracy.json", "w"), indent=1)
print(f"\n(per-plate details: {out}/accuracy.json)")
PY
