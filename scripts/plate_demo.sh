#!/usr/bin/env bash
# The closed loop on a plate image (issue #6): draws a whole plate at 0.1 mm/px
# with the simulator (no free-licensed weld photograph could be had offline),
# writes its true bead axis, then lets the beadtrack tracker steer a 320 x 256
# camera window over the picture. Outputs in target/plate-demo/.
#
#   scripts/plate_demo.sh [path/to/beadtrack]
set -euo pipefail
bt=${1:-target/release/beadtrack}
out=target/plate-demo
rm -rf "$out"; mkdir -p "$out"
# The picture, and the true axis every 2 mm (the sweep's poses lie on it).
"$bt" render --scenario-file data/plates/s-curve-plate.toml -o "$out/plate.png" > "$out/plate.truth.json"
"$bt" render --scenario-file data/plates/s-curve-plate.toml --sweep 2 --out-dir "$out/sweep" > /dev/null
python3 - "$out" <<'PY'
import json, math, sys
out = sys.argv[1]
rows = [json.loads(l) for l in open(f"{out}/sweep/index.jsonl")]
with open(f"{out}/axis.csv", "w") as f:
    f.write("x_px,y_px\n")
    pts = [(r["truth"]["pose"]["x_mm"], r["truth"]["pose"]["y_mm"]) for r in rows]
    # The sweep stops short of the end: extend the last point along the bead to it.
    last = rows[-1]
    d = last["truth"]["distance_to_end_mm"]
    h = math.radians(last["bead_heading_deg"])
    pts.append((pts[-1][0] + d * math.cos(h), pts[-1][1] + d * math.sin(h)))
    for x, y in pts:
        # Plate pixel (i, j) has its centre at ((i + 0.5) 0.1, (j + 0.5) 0.1) mm.
        f.write(f"{x / 0.1 - 0.5:.3f},{y / 0.1 - 0.5:.3f}\n")
PY
# Start 2 mm along the bead, heading along it.
"$bt" track --plate-image "$out/plate.png" --mm-per-px 0.1 --start 17,54 --heading -29 \
  --truth "$out/axis.csv" --out "$out/run" --overlay "$out/path.png" --json > "$out/summary.json"
python3 -c "import json; s=json.load(open('$out/summary.json')); print({k: s[k] for k in ('images','mean_offset_mm','max_offset_mm','end_error_mm','stop_reason')})"
