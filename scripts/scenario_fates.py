#!/usr/bin/env python3
"""How the thesis's general-mode pipeline fares along each scenario's bead.

Renders a sweep of frames along the bead with `beadtrack render --sweep`, runs
`beadtrack detect` on them, and prints one line per frame position: the
detected rectangle's width against the true bead width, and the angle between
the detected orientation and the true bead direction. Standard library only.

    cargo build --release -p beadtrack-cli
    python3 scripts/scenario_fates.py seq1a seq2b seq3 seq4 edge-end shadow
"""
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

BIN = Path(__file__).resolve().parent.parent / "target" / "release" / "beadtrack"
CONFIG = Path(__file__).resolve().parent.parent / "configs" / "samples.toml"


def run(*args):
    return subprocess.run([str(BIN), *args], check=False, capture_output=True, text=True).stdout


def fates(name, step_mm, work):
    out = work / name
    run("render", "--scenario", name, "--sweep", str(step_mm), "--out-dir", str(out))
    scen = run("scenarios", "--show", name)
    mm_per_px = 0.1
    for line in scen.splitlines():
        if line.strip().startswith("mm_per_px"):
            mm_per_px = float(line.split("=")[1])
    det = {}
    for line in run("detect", "--config", str(CONFIG), str(out)).splitlines():
        d = json.loads(line)
        det[Path(d["file"]).name] = d
    good, rows = 0, []
    index = [json.loads(l) for l in (out / "index.jsonl").read_text().splitlines()]
    widths = sorted(d["width_px"] for d in det.values() if d.get("found"))
    typical = widths[len(widths) // 2] if widths else 0.0
    for e in index:
        d = det.get(e["file"], {})
        edge = " E" if e["truth"]["plate_edge_in_view"] else ""
        if not d.get("found"):
            rows.append(f"{e['s_mm']:.0f}:none{edge}")
            continue
        # regionprops angles are counter-clockwise on screen; headings are y-down.
        diff = ((d["orientation_deg"] + e["bead_heading_deg"] + 90) % 180) - 90
        rows.append(
            f"{e['s_mm']:.0f}:w{d['width_px'] * mm_per_px:.1f}/l{d['length_px'] * mm_per_px:.0f}mm/{diff:+.0f}°{edge}"
        )
        good += abs(diff) < 5 and d["width_px"] < 1.5 * typical
    print(f"{name}: {good}/{len(index)} frames with |angle error| < 5° and width < 1.5 × the median width")
    print("  " + " ".join(rows))


def main():
    names = sys.argv[1:] or ["seq1a", "seq2b", "seq3", "seq4", "edge-end", "shadow"]
    with tempfile.TemporaryDirectory() as tmp:
        for n in names:
            fates(n, 10, Path(tmp))


if __name__ == "__main__":
    main()
