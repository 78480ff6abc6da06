#!/usr/bin/env python3
"""The web page's cost to the pipeline: the pipeline rate (frames processed per second, from
/metrics) in alternating windows with 0 and with VIEWERS viewers that load what the page loads
(/frame.jpg at 5 Hz, /depth.jpg every 5th picture, /api/status at 2 Hz). Windows alternate
(0, N, 0, N, ...) so drift of a shared machine falls on both. Prints one line per window and
the medians, and their ratio.

Usage: web_viewers.py --url http://127.0.0.1:8081 [--viewers 4] [--window 20] [--rounds 3]
"""

import argparse
import http.client
import re
import statistics
import threading
import time
import urllib.parse


def counters(url):
    u = urllib.parse.urlparse(url)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=10)
    conn.request("GET", "/metrics")
    text = conn.getresponse().read().decode()
    conn.close()
    get = lambda name: float(re.search(rf"^{name} (\S+)$", text, re.M).group(1))
    return get("superpose_frames_processed_total"), get("superpose_frames_dropped_total")


def viewer(url, stop, counts, i):
    u = urllib.parse.urlparse(url)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=10)
    n, next_status = 0, 0.0
    while not stop.is_set():
        t = time.monotonic()
        for path in ["/frame.jpg"] + (["/depth.jpg"] if n % 5 == 0 else []):
            conn.request("GET", path)
            r = conn.getresponse()
            r.read()
            if r.status == 200:
                counts[i] += 1
        if t >= next_status:
            conn.request("GET", "/api/status")
            conn.getresponse().read()
            next_status = t + 0.5
        n += 1
        stop.wait(max(0.0, 0.2 - (time.monotonic() - t)))
    conn.close()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--viewers", type=int, default=4)
    ap.add_argument("--window", type=float, default=20.0)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    rates = {0: [], a.viewers: []}
    for r in range(a.rounds):
        for v in (0, a.viewers):
            stop = threading.Event()
            counts = [0] * v
            threads = [threading.Thread(target=viewer, args=(a.url, stop, counts, i)) for i in range(v)]
            for t in threads:
                t.start()
            time.sleep(1.0)  # the viewers' first requests
            (f0, d0), t0 = counters(a.url), time.monotonic()
            time.sleep(a.window)
            (f1, d1), t1 = counters(a.url), time.monotonic()
            stop.set()
            for t in threads:
                t.join()
            rate = (f1 - f0) / (t1 - t0)
            rates[v].append(rate)
            pictures = sum(counts) / (t1 - t0 + 1.0)
            print(f"round {r + 1}: {v} viewers: pipeline {rate:.1f} frames/s, "
                  f"{(d1 - d0) / (t1 - t0):.1f} dropped/s; pictures served {pictures:.1f}/s")
    m0, mv = statistics.median(rates[0]), statistics.median(rates[a.viewers])
    print(f"median pipeline rate: 0 viewers {m0:.1f} frames/s, {a.viewers} viewers {mv:.1f} frames/s; ratio {mv / m0:.3f}")


if __name__ == "__main__":
    main()
