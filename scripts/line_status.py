#!/usr/bin/env python3
"""The line's status from the broker: reads `mosquitto_sub -v -t 'PREFIX/#'` lines on stdin
(topic, space, payload; docs/mqtt.md) and prints, every second, one row per cell: online or
offline, its state, whether the pose is valid, the results per second, the last confidence
and position, and the error code."""

import json
import sys
import time

cells = {}
last_print = time.monotonic()


def row(cell, c, dt):
    rate = c.get("results", 0) / dt
    c["results"] = 0
    r = c.get("result") or {}
    p = r.get("pose_camera") or {}
    s = c.get("state") or {}
    pos = f"{p.get('x_mm', 0):7.1f} {p.get('y_mm', 0):7.1f} {p.get('z_mm', 0):7.1f}" if p else " " * 23
    return (f"{cell:8} {c.get('status', '?'):8} {s.get('state', '?'):24} "
            f"{'valid' if s.get('pose_valid') else 'no pose':8} {rate:5.1f}/s "
            f"{r.get('confidence', 0):5.2f}  {pos}  error {s.get('error_code', '?')}")


print(f"{'cell':8} {'status':8} {'state':24} {'pose':8} {'results':>7} {'conf':>5}  "
      f"{'x mm':>7} {'y mm':>7} {'z mm':>7}")
for line in sys.stdin:
    topic, _, payload = line.rstrip("\n").partition(" ")
    parts = topic.split("/")
    if len(parts) < 3:
        continue
    cell, kind = parts[-2], parts[-1]
    c = cells.setdefault(cell, {})
    if kind == "status":
        c["status"] = payload
    elif kind == "state":
        c["state"] = json.loads(payload)
    elif kind == "result":
        c["result"] = json.loads(payload)
        c["results"] = c.get("results", 0) + 1
    now = time.monotonic()
    if now - last_print >= 1.0:
        for name in sorted(cells):
            print(row(name, cells[name], now - last_print))
        print()
        last_print = now
