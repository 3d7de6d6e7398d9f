#!/usr/bin/env python3
"""ABB EGM peer test, the other direction: a controller built on ABB's
message definitions (from abb_robot_client or ABBRobotEGM) drives
`beadtrack track --robot egm://...` and decodes every reply with those
definitions. Each reply must parse as the expected type, carry the expected
mtype and be IsInitialized() (every required field present).

usage: egm_controller.py PB2_MODULE MODE SENSOR_PORT START_X START_Y HEADING_DEG PID

Runs until process PID (beadtrack track) exits, at most 120 s.

The robot model is minimal: in pose mode it moves toward the planned target
at 250 mm/s; in path mode it runs at 20 mm/s plus the lateral
correction; the path runs along HEADING_DEG (the bead's direction, as a
taught path would). Prints one JSON line; exits 1 on any bad reply.
"""
import importlib
import json
import math
import os
import socket
import sys
import time

mod, mode, port = sys.argv[1], sys.argv[2], int(sys.argv[3])
x, y = float(sys.argv[4]), float(sys.argv[5])
heading, pid = math.radians(float(sys.argv[6])), int(sys.argv[7])
pb = importlib.import_module(mod)
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
s.setblocking(False)
# Tool looking down: 180 degrees about x, as beadtrack's cell assumes.
quat = (0.0, 1.0, 0.0, 0.0)
z = 300.0
target = (x, y)
lateral, along = 0.0, 0.0
counts = {"sent": 0, "replies": 0, "not_initialized": 0, "wrong_type": 0, "non_finite": 0, "missing": 0}
want = pb.EgmHeader.MSGTYPE_CORRECTION if mode == "pose" else pb.EgmHeader.MSGTYPE_PATH_CORRECTION
start = time.monotonic()
seq = 0


def alive(p):
    try:
        os.kill(p, 0)
        return True
    except OSError:
        return False


while alive(pid) and time.monotonic() - start < 120:
    seq += 1
    r = pb.EgmRobot()
    r.header.seqno, r.header.tm, r.header.mtype = seq, int((time.monotonic() - start) * 1000), pb.EgmHeader.MSGTYPE_DATA
    c = r.feedBack.cartesian
    if mode == "path":
        px = x + along * math.cos(heading) - lateral * math.sin(heading)
        py = y + along * math.sin(heading) + lateral * math.cos(heading)
    else:
        px, py = x, y
    c.pos.x, c.pos.y, c.pos.z = px, py, z
    c.orient.u0, c.orient.u1, c.orient.u2, c.orient.u3 = quat
    r.planned.cartesian.CopyFrom(c)
    r.motorState.state = pb.EgmMotorState.MOTORS_ON
    r.mciState.state = pb.EgmMCIState.MCI_RUNNING
    r.rapidExecState.state = pb.EgmRapidCtrlExecState.RAPID_RUNNING
    r.mciConvergenceMet = True
    s.sendto(r.SerializeToString(), ("127.0.0.1", port))
    counts["sent"] += 1
    deadline = time.monotonic() + 0.004
    answered = False
    while time.monotonic() < deadline:
        try:
            buf, _ = s.recvfrom(65536)
        except BlockingIOError:
            time.sleep(0.0002)
            continue
        counts["replies"] += 1
        m = pb.EgmSensor() if mode == "pose" else pb.EgmSensorPathCorr()
        m.ParseFromString(buf)
        if not m.IsInitialized():
            counts["not_initialized"] += 1
        if m.header.mtype != want:
            counts["wrong_type"] += 1
        if mode == "pose":
            p = m.planned.cartesian.pos
            vals = [p.x, p.y, p.z]
            if all(math.isfinite(v) for v in vals):
                target = (p.x, p.y)
        else:
            vals = [m.pathCorr.pos.x, m.pathCorr.pos.y, m.pathCorr.pos.z]
            if all(math.isfinite(v) for v in vals):
                lateral += max(-1.0, min(1.0, m.pathCorr.pos.y - lateral))
        if not all(math.isfinite(v) for v in vals):
            counts["non_finite"] += 1
        answered = True
    if not answered and alive(pid):
        counts["missing"] += 1
    if mode == "pose":
        dx, dy = target[0] - x, target[1] - y
        d = math.hypot(dx, dy)
        k = min(1.0, 1.0 / d) if d > 0 else 1.0  # 250 mm/s at 4 ms
        x, y = x + dx * k, y + dy * k
    else:
        along += 0.08
print(json.dumps(dict(counts, module=mod, mode=mode)))
bad = counts["not_initialized"] + counts["wrong_type"] + counts["non_finite"]
sys.exit(1 if bad or counts["replies"] < counts["sent"] * 0.95 else 0)
