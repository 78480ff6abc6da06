#!/usr/bin/env python3
"""`superpose eval` offline against `--realtime` on the same scenes (issue 13, item 6): the
offline run processes every frame however long it takes; the real-time run plays the frames at
30 fps against the pipeline's measured cost (or a declared one), drops what a busy pipeline
misses, and scores every PLC read. Prints one line per scene: ADD-S@0.1 d offline and of the
reads, wrong poses of both, frames processed and dropped, the held result's age.

Usage: scripts/realtime_compare.py [--cost measured|TRACK_MS,SEARCH_MS] [--init click] SCENE_DIR...
(SCENE_DIR: a BOP dataset folder, e.g. out/corpus/runs/g40cad_fast_102). Uses
target/release/superpose (or --bin DIR).
"""

import argparse
import json
import subprocess
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cost", default="measured")
    ap.add_argument("--init", default="click")
    ap.add_argument("--bin", default=str(ROOT / "target" / "release"))
    ap.add_argument("scenes", nargs="+")
    a = ap.parse_args()
    exe = str(Path(a.bin) / "superpose")
    print(f"{'scene':32} {'offline':>8} {'wrong':>5} | {'reads':>8} {'wrong':>5} {'proc':>5} {'drop':>5} {'age p50':>8} {'age p95':>8}  ({a.cost})")
    with tempfile.TemporaryDirectory() as tmp:
        for scene in a.scenes:
            reports = []
            for extra in ([], ["--realtime", a.cost]):
                out = Path(tmp) / f"r{len(reports)}.json"
                subprocess.run([exe, "eval", "--dataset", scene, "--init", a.init, "--report", str(out), *extra],
                               check=True, capture_output=True)
                reports.append(json.loads(out.read_text()))
            off, rt = reports
            r = rt["realtime"]
            age = r["result_age_ms"]
            print(f"{Path(scene).name:32} {100 * off['adds_accuracy_0.1d']:7.1f}% {off['wrong_pose_frames']:5d} | "
                  f"{100 * r['adds_accuracy_0.1d']:7.1f}% {r['wrong_pose_reads']:5d} {r['frames_processed']:5d} "
                  f"{r['frames_dropped']:5d} {age['p50'] or 0:8.0f} {age['p95'] or 0:8.0f}")


if __name__ == "__main__":
    main()
