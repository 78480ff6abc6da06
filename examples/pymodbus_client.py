#!/usr/bin/env python3
"""An integrator's client for superpose's register map (docs/registers.md), with pymodbus
(`pip install pymodbus`): waits for a valid pose and prints one result as JSON — the pose in
the camera frame (registers 0-35), and with `[robot]` the pose in the robot's base frame and
the pick (120-169), taken from the same result (their sequence numbers agree).

    python3 examples/pymodbus_client.py [--host 127.0.0.1] [--port 502] [--unit 1]

With `--trigger ID` (trigger mode: `[trigger] mode = "trigger"`): one pick cycle instead —
trigger (command 9, ID in 204), wait until 180 says done with ID, then every part the trigger
found (command 10 between them), printed as a JSON list, most pickable first.

tests/daemon.rs runs it against the daemon and checks every number it prints. Word order
"big" (ABCD, the default of `[modbus] word_order`)."""
import argparse
import json
import struct
import sys
import time

from pymodbus.client import ModbusTcpClient

POSE_VALID = 1 << 3


def f32(regs, i):
    """The float in registers i, i + 1 (high word first)."""
    return struct.unpack(">f", struct.pack(">HH", regs[i], regs[i + 1]))[0]


def u32(regs, i):
    return (regs[i] << 16) | regs[i + 1]


def result(r, b):
    """One result from registers 0-34 and 120-189: the pose, the robot block, the pick, and
    in trigger mode which part of the trigger it is."""
    out = {
        "status": r[1], "state": r[2], "error": r[3], "seq": u32(r, 4), "frame": u32(r, 6),
        "xyz_mm": [f32(r, 10), f32(r, 12), f32(r, 14)],
        "quaternion_wxyz": [f32(r, 16), f32(r, 18), f32(r, 20), f32(r, 22)],
        "confidence": f32(r, 30),
    }
    if b[16]:
        out["robot"] = {
            "convention": b[16], "seq": u32(b, 0),
            "xyz_mm": [f32(b, 2), f32(b, 4), f32(b, 6)],
            "rotation": [f32(b, 8), f32(b, 10), f32(b, 12), f32(b, 14)],
        }
    if b[42]:
        out["pick"] = {
            "point": b[42], "seq": u32(b, 20), "reachable": bool(b[43]), "tilt_deg": f32(b, 44),
            "xyz_mm": [f32(b, 22), f32(b, 24), f32(b, 26)],
            "rotation": [f32(b, 28), f32(b, 30), f32(b, 32), f32(b, 34)],
            "approach_mm": [f32(b, 36), f32(b, 38), f32(b, 40)],
        }
    if b[60] & (1 << 4):
        out["trigger"] = {"id": b[61], "outcome": b[62], "found": b[63], "index": b[64],
                          "pickability": b[65] / 1000.0, "time_ms": b[66]}
    return out


def command(c, unit, code, trigger_id=0, timeout=60.0):
    """Runs command `code` (200, with the trigger id in 204) and returns register 211."""
    seq = (c.read_holding_registers(203, count=1, slave=unit).registers[0] + 1) & 0xFFFF
    c.write_registers(200, [code, 0, 0, seq, trigger_id], slave=unit)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        done = c.read_holding_registers(210, count=2, slave=unit).registers
        if done[0] == seq and done[1] != 1:
            return done[1]
        time.sleep(0.02)
    sys.exit(f"command {code} not acknowledged within {timeout} s")


def pick_cycle(c, unit, trigger_id):
    """One trigger and every part it found."""
    if command(c, unit, 9, trigger_id) != 0:
        sys.exit("trigger rejected (not in trigger mode?)")
    t = c.read_input_registers(180, count=7, slave=unit).registers
    if not t[0] & 4 or t[1] != trigger_id:
        sys.exit(f"trigger {trigger_id}: not done ({t})")
    parts = []
    for _ in range(t[3]):
        r = c.read_input_registers(0, count=35, slave=unit).registers
        b = c.read_input_registers(120, count=70, slave=unit).registers
        if not r[1] & POSE_VALID:
            sys.exit(f"trigger {trigger_id}: part {len(parts) + 1} not valid")
        parts.append(result(r, b))
        command(c, unit, 10)
    return parts


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=502)
    ap.add_argument("--unit", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=180.0, help="seconds to wait for a valid pose")
    ap.add_argument("--trigger", type=int, metavar="ID", help="one pick cycle with this trigger id")
    a = ap.parse_args()
    c = ModbusTcpClient(a.host, port=a.port)
    if not c.connect():
        sys.exit(f"cannot connect to {a.host}:{a.port}")
    if a.trigger is not None:
        print(json.dumps(pick_cycle(c, a.unit, a.trigger)))
        return
    end = time.monotonic() + a.timeout
    while True:
        r = c.read_input_registers(0, count=35, slave=a.unit).registers
        b = c.read_input_registers(120, count=70, slave=a.unit).registers
        # A valid pose, and the robot block of the same result (or no [robot] at all).
        if r[1] & POSE_VALID and (b[16] == 0 or u32(b, 0) == u32(r, 4)):
            break
        if time.monotonic() > end:
            sys.exit(f"no valid pose within {a.timeout} s (status {r[1]:#06x}, error {r[3]})")
        time.sleep(0.05)
    print(json.dumps(result(r, b)))


if __name__ == "__main__":
    main()
