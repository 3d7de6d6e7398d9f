#!/usr/bin/env python3
"""KUKA RSI peer test: RSIPI's EchoServer (a controller emulator we did not
write) against beadtrack's RSI link.

usage: rsi_echo.py SENSOR_PORT PID MIN_CYCLES WORKDIR

Runs the echo server, which sends <Rob> to 127.0.0.1:SENSOR_PORT every 4 ms
and checks each <Sen> reply (Type ImFree, the IPOC echo, on time), until
process PID (beadtrack track) exits. Prints one JSON line of its counters and
exits 1 unless it ran MIN_CYCLES cycles, stayed attached, found no malformed
reply, and at most 1 % of the cycles late (a reply late by a cycle: on a shared 2-core machine
the tracker is sometimes not scheduled within 4 ms; reply latency is a target
of `beadtrack bench`, not of this conformance test). A malformed reply (a
wrong Type or IPOC) is never waived. (Regression: CI of 2026-12-20 failed on
3 late replies in 2729 cycles while the shared machine was loaded.)

The echo server binds 0.0.0.0:50000 (hard-coded): run this inside a network
namespace (`unshare -n`), as scripts/peers/run.sh does.
"""
import json
import os
import sys
import time
from pathlib import Path

port, pid, min_cycles, work = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), Path(sys.argv[4])
work.mkdir(parents=True, exist_ok=True)
os.chdir(work)  # importing the echo server creates ./logs/echo_server.log

from RSIPI.context import context  # noqa: E402
from RSIPI.rsi_echo_server import EchoServer  # noqa: E402

cfg = work / "RSI_EthernetConfig.xml"
cfg.write_text(
    Path(context("basic")).read_text(encoding="utf-8-sig")
    .replace("<IP_NUMBER>10.10.10.10</IP_NUMBER>", "<IP_NUMBER>127.0.0.1</IP_NUMBER>")
    .replace("<PORT>64000</PORT>", f"<PORT>{port}</PORT>")
)
srv = EchoServer(str(cfg), delay_ms=4, mode="relative", timeout_packets=100)
# Late replies ("no reply in time") apart from malformed ones (a wrong Type
# or IPOC), which the echo server counts together.
late = [0]
_register = srv._register_faulty_packet


def _counted(reason, count=1):
    if str(reason).startswith("no reply in time"):
        late[0] += count
    return _register(reason, count)


srv._register_faulty_packet = _counted
srv.start()
first = srv.ipoc_value
deadline = time.monotonic() + 120


def alive(p):
    try:
        os.kill(p, 0)
        return True
    except OSError:
        return False


while srv.running and alive(pid) and time.monotonic() < deadline:
    time.sleep(0.005)
cycles = (srv.ipoc_value - first) // srv.ipoc_increment
srv.stop()
result = {
    "cycles": cycles,
    "faulty_packets": srv.faulty_packets,
    "late_packets": late[0],
    "broke_off": not srv.running and srv.faulty_packets > srv.timeout_packets,
    "attached": srv._attached,
    "rist": srv.state["RIst"],
}
print(json.dumps(result))
malformed = srv.faulty_packets - late[0]
ok = cycles >= min_cycles and malformed == 0 and late[0] <= max(1, cycles // 100)
sys.exit(0 if ok and srv._attached and not result["broke_off"] else 1)
