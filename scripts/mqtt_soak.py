#!/usr/bin/env python3
"""Five minutes on a real broker: Debian's mosquitto (127.0.0.1:1886) and mosquitto_sub, the
demo daemon (camera at 30 fps) publishing with [mqtt] queue = 300. The broker runs UP1 s
(default 120), is killed for DOWN s (default 30), restarted and runs UP2 s (default 150).
Prints results published (the result sequence's span) and received, the ones lost while the
broker was up, the backlog delivered after the restart against the queue's bound, and the
reconnect time. Needs the demo scene (scripts/demo.sh) and a release build.

Usage: mqtt_soak.py [UP1 DOWN UP2]"""

import json
import os
import signal
import subprocess
import sys
import threading
import time

UP1, DOWN, UP2 = (float(a) for a in (sys.argv[1:4] if len(sys.argv) >= 4 else (120, 30, 150)))
PORT, QUEUE = 1886, 300
root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
os.chdir(root)
conf = "out/demo/mqtt-soak-mosquitto.conf"
with open(conf, "w") as f:
    f.write(f"listener {PORT} 127.0.0.1\nallow_anonymous true\npersistence false\n")
cfg = open("config/demo.toml").read().replace('"../out/demo/', '"')
cfg = cfg.replace('listen = "127.0.0.1:8080"', 'listen = "127.0.0.1:8083"')
cfg += f'\n[mqtt]\nbroker = "127.0.0.1:{PORT}"\ntopic_prefix = "soak"\nqueue = {QUEUE}\n'
with open("out/demo/mqtt-soak.toml", "w") as f:
    f.write(cfg)


def broker():
    p = subprocess.Popen(["/usr/sbin/mosquitto", "-c", conf], stderr=subprocess.DEVNULL)
    time.sleep(0.3)
    return p


def subscriber(sink):
    p = subprocess.Popen(["mosquitto_sub", "-h", "127.0.0.1", "-p", str(PORT), "-t", "soak/#", "-v", "-q", "1"],
                         stdout=subprocess.PIPE, text=True)

    def read():
        for line in p.stdout:
            topic, _, payload = line.rstrip("\n").partition(" ")
            if topic.endswith("/result"):
                sink.append((time.time(), json.loads(payload)))
    threading.Thread(target=read, daemon=True).start()
    return p


first, second = [], []
b, s = broker(), subscriber(first)
daemon = subprocess.Popen(["./target/release/superpose", "run", "--config", "out/demo/mqtt-soak.toml",
                           "--listen", "127.0.0.1:5024"], stderr=subprocess.DEVNULL)
time.sleep(UP1)
b.kill(); b.wait(); s.kill(); s.wait()
killed = time.time()
time.sleep(DOWN)
b = broker()
restarted = time.time()
s = subscriber(second)
time.sleep(UP2)
daemon.send_signal(signal.SIGTERM); daemon.wait()
time.sleep(1.0)
s.kill(); b.kill()

seqs1 = [r["seq"] for _, r in first]
arrived2 = second[0][0] if second else None
backlog = [r for _, r in second if r["time_unix_ms"] / 1000.0 < arrived2]
live = [r["seq"] for _, r in second if r["time_unix_ms"] / 1000.0 >= arrived2]
allseq = set(seqs1) | {r["seq"] for _, r in second}
span = max(allseq) - min(allseq) + 1
gaps = lambda xs: (max(xs) - min(xs) + 1 - len(set(xs))) if xs else 0
in_order = lambda xs: all(a < b for a, b in zip(xs, xs[1:]))
print(f"published {span} results (sequence {min(allseq)}..{max(allseq)}), received {len(allseq)}")
print(f"broker up {UP1:.0f} s: {len(seqs1)} received, {gaps(seqs1)} lost, in order: {in_order(seqs1)}")
outage = max(allseq) and (min(live) - max(seqs1) - 1 if live and seqs1 else 0)
print(f"broker down {DOWN:.0f} s: {outage} results published meanwhile, {len(backlog)} delivered after the restart "
      f"(queue {QUEUE})")
print(f"after the restart: first message {arrived2 - restarted:.2f} s after the broker was back; "
      f"{len(live)} live results, {gaps(live)} lost, in order: {in_order(live)}")
