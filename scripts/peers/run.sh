#!/usr/bin/env bash
# Robot-link peer tests against code we did not write (issue #7):
# - KUKA RSI: RSIPI's EchoServer drives `beadtrack track --robot rsi://`;
# - ABB EGM: abb_robot_client's and ABBRobotEGM's EGM clients answer
#   `beadtrack robot-emulator egm`, and a controller built on their message
#   definitions drives `beadtrack track --robot egm://` and checks every reply.
# Everything runs inside a fresh network namespace (only loopback), because
# the peers bind 0.0.0.0 and RSIPI a hard-coded port.
#
# usage: scripts/peers/run.sh BEADTRACK_BINARY PYTHON    (as root, for unshare -n)
set -euo pipefail
bt=$(realpath "$1"); py="$(cd "$(dirname "$2")" && pwd)/$(basename "$2")"  # not realpath: a venv python is a symlink
here=$(cd "$(dirname "$0")" && pwd)
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
if [ -z "${BEADTRACK_IN_NETNS:-}" ]; then
  exec unshare -n env BEADTRACK_IN_NETNS=1 "$0" "$@"
fi
ip link set lo up

wait_port() { # the port a `beadtrack track` prints on stderr
  for _ in $(seq 100); do
    p=$(grep -o 'listening on 127.0.0.1:[0-9]*' "$1" 2>/dev/null | sed 's/.*://' || true)
    if [ -n "$p" ]; then echo "$p"; return 0; fi
    sleep 0.05
  done
  echo "no port in $1" >&2; cat "$1" >&2; return 1
}

check_run() { # summary.json of a track run: bead_end, mean offset below 0.1 mm
  "$py" -c '
import json, sys
d = json.load(open(sys.argv[1]))
print(sys.argv[2], "track:", d["images"], "images, mean", round(d["mean_offset_mm"], 3), "mm, max", round(d["max_offset_mm"], 3), "mm,", d["stop_reason"])
sys.exit(0 if d["stop_reason"] == "bead_end" and d["mean_offset_mm"] < 0.1 else 1)' "$1" "$2"
}

echo "== KUKA RSI: RSIPI EchoServer drives beadtrack track --robot rsi://"
"$bt" track --robot rsi://127.0.0.1:49152 --anchor-start --json --out "$out/rsi" > "$out/rsi.json" 2> "$out/rsi.err" &
tpid=$!
wait_port "$out/rsi.err" > /dev/null
"$py" "$here/rsi_echo.py" 49152 "$tpid" 1000 "$out/rsipi"
wait "$tpid"
grep 'link:' "$out/rsi.err"
check_run "$out/rsi.json" rsi

for pkg in abb_robot_client ABBRobotEGM; do
  for mode in pose path; do
    echo "== ABB EGM: $pkg client ($mode) answers beadtrack robot-emulator egm"
    "$py" "$here/egm_client.py" "$pkg" "$mode" 6510 500 > "$out/client.json" &
    cpid=$!
    sleep 1  # the client binds before the emulator sends
    "$bt" robot-emulator egm --mode "$mode" --sensor 127.0.0.1:6510 --cycles 520 --quit-when-silent-s 0.5 > "$out/emu.json"
    wait "$cpid"
    cat "$out/client.json"; cat "$out/emu.json"
    "$py" -c '
import json, sys
d = json.load(open(sys.argv[1]))
ok = d["replies"] >= 500 and d["malformed"] == 0 and d["non_finite"] == 0 and d["max_step_mm"] <= 2.0
sys.exit(0 if ok else 1)' "$out/emu.json"
  done
done

# Path correction moves the robot at the controller's pace, not a step a
# frame: the run took 361 to 403 images (2026-12-21), and hit the
# default cap of 400 once. The cap is a safety stop, not what is checked
# (bead_end and the offsets are), so these runs get room: the shipped
# config with the beadtrack cap at 1200.
sed 's/^max_images = 400            # stop after this many images/max_images = 1200/' \
  "$here/../../configs/track.toml" > "$out/egm-track.toml"
grep -q '^max_images = 1200' "$out/egm-track.toml"
for mod in abb_robot_client._egm_protobuf.egm_pb2 ABBRobotEGM._egm_protobuf.egm_pb2; do
  for mode in pose path; do
    echo "== ABB EGM: a controller on $mod ($mode) drives beadtrack track --robot egm://"
    "$bt" track --robot egm://127.0.0.1:0 --egm-mode "$mode" --config "$out/egm-track.toml" --anchor-start --json --out "$out/egm-$mode" > "$out/egm.json" 2> "$out/egm.err" &
    tpid=$!
    port=$(wait_port "$out/egm.err")
    # seq1a's bead runs from (20, 85) to (280, 15) mm: -15.07 degrees.
    "$py" "$here/egm_controller.py" "$mod" "$mode" "$port" 500 0 -15.07 "$tpid"
    wait "$tpid"
    grep 'link:' "$out/egm.err"
    check_run "$out/egm.json" "egm-$mode"
    rm -rf "$out/egm-$mode"
  done
done
echo "== peers ok"
