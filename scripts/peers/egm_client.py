#!/usr/bin/env python3
"""ABB EGM peer test: a sensor-side EGM client we did not write
(abb_robot_client 0.4 or ABBRobotEGM 1.0, with ABB's egm.proto compiled in)
against `beadtrack robot-emulator egm`.

usage: egm_client.py PACKAGE MODE PORT N
  PACKAGE: abb_robot_client | ABBRobotEGM;  MODE: pose | path

Binds PORT, receives N EgmRobot messages from the emulator (parsed by the
package's own code), checks what they carry, and answers each one: a pose
target 0.1 mm further along x (pose) or a lateral path correction (path).
Prints one JSON line; exits 1 on any check that fails.
"""
import json
import socket
import sys

package, mode, port, n = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
if package == "abb_robot_client":
    from abb_robot_client.egm import EGM
else:
    from ABBRobotEGM import EGM

egm = EGM(port=port)
# Loopback only (the package binds 0.0.0.0).
egm.socket.close()
egm.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
egm.socket.bind(("127.0.0.1", port))

got, bad = 0, []
first = None
while got < n:
    ok, st = egm.receive_from_robot(timeout=5.0)
    if not ok:
        bad.append(f"timeout after {got} messages")
        break
    got += 1
    if package == "abb_robot_client":
        pos = list(st.cartesian[0])
        quat = list(st.cartesian[1])
    else:
        pos = [st.cartesian.pos.x, st.cartesian.pos.y, st.cartesian.pos.z]
        quat = [st.cartesian.orient.u0, st.cartesian.orient.u1, st.cartesian.orient.u2, st.cartesian.orient.u3]
    if not (st.motors_on and st.rapid_running):
        bad.append(f"message {got}: motors_on={st.motors_on} rapid_running={st.rapid_running}")
    norm = sum(q * q for q in quat) ** 0.5
    if abs(norm - 1.0) > 1e-6:
        bad.append(f"message {got}: quaternion norm {norm}")
    if first is None:
        first = (pos, quat)
    if mode == "pose":
        target = [first[0][0] + 0.1 * got, first[0][1], first[0][2]]
        egm.send_to_robot_cart(target, first[1])
    else:
        egm.send_to_robot_path_corr([0.0, min(0.01 * got, 2.0), 0.0], age=1)
egm.close()
print(json.dumps({"package": package, "mode": mode, "received": got, "problems": bad[:5]}))
sys.exit(1 if bad or got < n else 0)
