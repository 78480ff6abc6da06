#!/usr/bin/env python3
"""The development corpus (issue 12): many parts x scenarios x seeds x init modes, each run
rendered by `hw-sim render` and evaluated by `superpose eval`, in parallel and resumable (a run
whose report exists is not run again). Writes out/corpus/summary.json and summary.md: every
run's ADD-S, wrong poses, false poses, recovery and latency, per-part and per-scenario tables,
and the confidence's calibration pooled over all runs (`superpose calibrate`), for the parts
tuned on and for the held-out parts separately.

Usage: scripts/corpus.sh [--jobs N] [--seeds N] [--frames N] [--long-frames N]
                         [--parts a,b] [--scenarios a,b] [--inits a,b] [--out DIR]
                         [--seed-base N] [--streams realsense|kinect]

A scene's seed is seed-base + 17 x (seed number) + the scenario's place in the full list, so a
subset of scenarios renders the same scenes as the whole corpus; another --seed-base gives
scenes nobody tuned on (corpora before this rule numbered a subset's scenarios from 0: their
folders' seeds say which scene they hold). --streams renders every scene, the enrollment's
too, as that camera's V4L2 streams deliver it and superpose registers it (`hw-sim render
--streams`), instead of the aligned render.

Parts: `hw-sim gear` gears (teeth 12-80, module 0.5-3 mm, bores, hubs) and the real meshes
in ../shared/data. HELD_OUT parts are never used to choose a constant: their tables are
reported apart.
"""

import argparse
import concurrent.futures as cf
import json
import os
import statistics
import subprocess
import sys
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = ROOT / "target" / "release"  # --bin: another build's (a baseline)

# name: hw-sim gear arguments (mm), or ("mesh", path relative to the shared data, extra render args)
GEARS = {
    "g12": "--teeth 12 --module 2 --width 10 --bore 6",
    "g15m3": "--teeth 15 --module 3 --width 15 --bore 12",
    "g17": "--teeth 17 --module 1.25 --width 7 --bore 6",
    "g20": "--teeth 20 --module 1 --width 8 --bore 5",
    "g24hub": "--teeth 24 --module 1.5 --width 8 --bore 8 --hub-diameter 16 --hub-height 5",
    "g28": "--teeth 28 --module 1.5 --width 10",
    "g32hub": "--teeth 32 --module 0.8 --width 6 --bore 4 --hub-diameter 12 --hub-height 4",
    "g36hub": "--teeth 36 --module 1 --width 8 --bore 6 --hub-diameter 14 --hub-height 8",
    "g40": "--teeth 40 --module 0.5 --width 4 --bore 3",
    "g50hub": "--teeth 50 --module 1 --width 6 --bore 10 --hub-diameter 20 --hub-height 6",
    "g60": "--teeth 60 --module 0.75 --width 5 --bore 8",
    "g80": "--teeth 80 --module 0.5 --width 4 --bore 6",
    # As a CAD library exports them: a keyway (no rotational symmetry left), chamfers,
    # 30 000-60 000 triangles, the origin off the gear's centre.
    "g40cad": "--teeth 40 --module 1 --width 6 --bore 8 --keyway 2x1 --chamfer 0.4 --detail 3 --origin=12,-5,3",
    "g30cad": "--teeth 30 --module 1.25 --width 8 --bore 10 --hub-diameter 18 --hub-height 6 --keyway 3x1.5 --chamfer 0.5 --detail 3 --origin=-20,8,-4",
}
MESHES = {
    "industreal_gear": ("gear_industreal_isaacgymenvs/industreal_gear_small.obj", ["--symmetry-teeth", "20"]),
    # Declared as `superpose mesh-info` finds them (what `symmetry = "auto"` uses): a round peg
    # turns freely about its axis, a rectangular one by half turns, and both have their two
    # ends alike (a half-turn across the axis too: a box's three half-turns). The mustard
    # bottle's shape is 2-fold too, and left undeclared as a real bottle's label is not
    # 2-fold; but the shared copy has no label (its .mtl names texture_map.png, which is not
    # there), so it renders grey and its half-turn is counted sym-ADD-wrong where no colour
    # could tell it: read the mustard's sym-ADD as that, not as a fault.
    "peg_round": ("pegs_industreal_isaacgymenvs/industreal_round_peg_12mm.obj", ["--symmetry-continuous", "--symmetry-flip"]),
    "peg_rect": ("pegs_industreal_isaacgymenvs/industreal_rectangular_peg_12mm.obj", ["--symmetry-teeth", "2", "--symmetry-flip"]),
    "mustard": ("ycb_mustard_mesh_isaac_ros/textured_simple.obj", []),
    "banana": ("ycb_banana_textured_eleramp/textured_simple_reoriented.obj", []),
    "lmo_can": ("lmo_can_example_sam6d/obj_000005.ply", []),
}
SUPERPOSE = BIN / "superpose"
NO_VERIFY = False
TAG = ""  # --tag: reports named report_<init>_<tag>.json, so another build reuses the renders
ACCEPT = None  # --accept-confidence: the registration's threshold (measuring where it must lie)
STREAMS = []  # --streams, --camera: hw-sim render's extra arguments
HELD_OUT = {"g24hub", "g60", "g15m3", "peg_round", "banana", "g40cad", "g30cad"}
SCENARIOS = ["static", "slow", "fast", "noise", "occlusion", "clutter", "out_of_view", "long_absence"]
LONG = {"fast", "noise"}
INITS = ["gt-mask", "click", "reference"]


def shared_data():
    d = os.environ.get("SUPERPOSE_SHARED_DATA")
    for p in [d, ROOT.parent / "shared" / "data", Path("/work/shared/data")]:
        if p and Path(p).is_dir():
            return Path(p)
    sys.exit("corpus: no shared data (set SUPERPOSE_SHARED_DATA)")


def run(cmd, log):
    with open(log, "a") as f:
        r = subprocess.run(cmd, stdout=f, stderr=f)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed ({r.returncode}), see {log}")


def part_mesh(name, out, data):
    """The part's mesh file and its extra render arguments."""
    if name in GEARS:
        path = out / "parts" / f"{name}.obj"
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            run([BIN / "hw-sim", "gear", *GEARS[name].split(), "--out", path], out / "log.txt")
        return path, []
    rel, extra = MESHES[name]
    return data / rel, extra


RENDER_LOCKS = {}
RENDER_LOCKS_GUARD = threading.Lock()


def render(mesh, extra, scenario, frames, seed, dir, log):
    # One render per folder: the click and reference runs of a scene share it, and a run that
    # read frames while the other was still writing them failed on a half-written PNG.
    with RENDER_LOCKS_GUARD:
        lock = RENDER_LOCKS.setdefault(str(dir), threading.Lock())
    with lock:
        if not (dir / "scenario.json").exists():
            run([BIN / "hw-sim", "render", "--mesh", mesh, *extra, *STREAMS, "--scenario",
                 scenario, "--frames", str(frames), "--seed", str(seed), "--out", dir], log)


def enrolled_state(name, out, data):
    """A reference enrolled by one click on a static scene of the part (a seed no run uses)."""
    state = out / "parts" / f"{name}_state"
    dir = out / "parts" / f"{name}_enroll"
    if not (state / "reference.json").exists() and not (dir / "report.json").exists():
        mesh, extra = part_mesh(name, out, data)
        render(mesh, extra, "static", 5, 9001, dir, out / "log.txt")
        run([SUPERPOSE, "eval", "--dataset", dir, "--init", "click", "--state", state,
             "--report", dir / "report.json"], out / "log.txt")
    if not (state / "reference.json").exists():
        raise RuntimeError(f"{name}: the click on {dir} enrolled nothing, see {out / 'log.txt'}")
    return state


def one(job):
    name, scenario, seed, init, frames, out, data = job
    dir = out / "runs" / f"{name}_{scenario}_{seed}"
    report = dir / f"report_{init}{TAG}.json"
    if not report.exists():
        mesh, extra = part_mesh(name, out, data)
        log = dir.parent / f"{dir.name}.log"
        dir.parent.mkdir(parents=True, exist_ok=True)
        render(mesh, extra, scenario, frames, seed, dir, log)
        cmd = [SUPERPOSE, "eval", "--dataset", dir, "--init", init, "--report", report]
        if init == "reference":
            cmd += ["--state", enrolled_state(name, out, data)]
        if NO_VERIFY:
            cmd += ["--no-verify"]
        if ACCEPT is not None:
            cmd += ["--accept-confidence", str(ACCEPT)]
        run(cmd, log)
    r = json.load(open(report))
    return summarise(r, name, scenario, seed, init, report)


def recovery_frames(r):
    return r["max_frames_to_recover"]


def summarise(r, name, scenario, seed, init, report):
    occl = scenario == "occlusion"
    frames = r["per_frame"]
    d = r["diameter_mm"]
    if occl:
        # Frames with visib >= 0.3 (the issue's occlusion criterion).
        sel = [f for f in frames if f["visib_fract"] >= 0.3]
        right = sum(1 for f in sel if f.get("adds_mm") is not None and f["adds_mm"] < 0.1 * d)
        adds = right / len(sel) if sel else None
    else:
        adds = r["adds_accuracy_0.1d"] if r["frames_with_gt"] else None
    return {
        "part": name, "scenario": scenario, "seed": seed, "init": init,
        "held_out": name in HELD_OUT, "report": str(report),
        "frames": r["frames"], "frames_with_gt": r["frames_with_gt"],
        "adds": adds, "wrong_pose_frames": r["wrong_pose_frames"],
        # Reports from before the key: unknown.
        "sym_wrong_pose_frames": r.get("sym_wrong_pose_frames"),
        "false_pose_frames": r["false_pose_frames"], "symmetry_jumps": r["symmetry_jumps"],
        "loss_events": r["loss_events"], "max_frames_to_recover": recovery_frames(r),
        "e2e_p50_ms": r["latency_ms"]["end_to_end"]["p50"],
        "e2e_p99_ms": r["latency_ms"]["end_to_end"]["p99"],
        "auroc": r["confidence"]["auroc"],
    }


def pct(v):
    return "-" if v is None else f"{100 * v:.1f}"


def table(rows, key):
    groups = {}
    for row in rows:
        groups.setdefault(row[key], []).append(row)
    lines = [f"| {key} | runs | ADD-S@0.1d (min / median) | wrong poses | sym-ADD > 0.2 d | false poses | symmetry jumps | max recovery | e2e p50 ms |",
             "|---|---|---|---|---|---|---|---|---|"]
    for k, g in sorted(groups.items()):
        a = [x["adds"] for x in g if x["adds"] is not None]
        rec = [x["max_frames_to_recover"] for x in g if x["max_frames_to_recover"] is not None]
        lat = [x["e2e_p50_ms"] for x in g if x["e2e_p50_ms"] is not None]
        lines.append(f"| {k} | {len(g)} | {pct(min(a)) if a else '-'} / {pct(statistics.median(a)) if a else '-'} | "
                     f"{sum(x['wrong_pose_frames'] for x in g)} | {sum(x['sym_wrong_pose_frames'] or 0 for x in g)} | "
                     f"{sum(x['false_pose_frames'] for x in g)} | "
                     f"{sum(x['symmetry_jumps'] for x in g)} | {max(rec) if rec else '-'} | "
                     f"{f'{statistics.median(lat):.1f}' if lat else '-'} |")
    return "\n".join(lines)


def calibration(rows, out, tag):
    reports = [r["report"] for r in rows]
    if not reports:
        return None
    path = out / f"calibration_{tag}{TAG}.json"
    subprocess.run([SUPERPOSE, "calibrate", *reports, "--out", path],
                   stderr=subprocess.DEVNULL, check=True)
    return json.load(open(path))


def calibration_md(c, title):
    if c is None:
        return ""
    lines = [f"### Confidence, {title}", "",
             f"{c['poses']} published poses: {c['right']} right (< 0.1 d), {c['off']} off, {c['wrong']} wrong (> 0.2 d or of nothing); "
             f"AUROC {c['auroc'] if c['auroc'] is None else round(c['auroc'], 4)}.", "",
             "| confidence | poses | fraction right | wrong |", "|---|---|---|---|"]
    for b in c["bins"]:
        lines.append(f"| {b['from']:.1f}–{b['to']:.1f} | {b['poses']} | {pct(b['right_fraction'])} | {b['wrong']} |")
    s, a = c["safe_threshold"], c["at_default"]
    lines += ["", f"Lowest threshold with ≤ 1 wrong in 10 000: {s['threshold']:.3f} (keeps {s['kept']}, {s['wrong_kept']} wrong, "
              f"{pct(s['right_kept_fraction'])} % of the right). At the default {a['threshold']:.2f}: keeps {a['kept']}, "
              f"{a['wrong_kept']} wrong, {pct(a['right_kept_fraction'])} % of the right.", ""]
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--long-frames", type=int, default=300)
    ap.add_argument("--parts", default=",".join([*GEARS, *MESHES]))
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--inits", default=",".join(INITS))
    ap.add_argument("--out", default=str(ROOT / "out" / "corpus"))
    ap.add_argument("--no-verify", action="store_true", help="publish every pose found, with its evidence (measures the verification)")
    ap.add_argument("--tag", help="name the reports report_<init>_<tag>.json: another build (--bin) evaluated on the same renders, without copying them")
    ap.add_argument("--accept-confidence", type=float, help="the registration's acceptance threshold (to measure where it must lie: every candidate's confidence is in the reports)")
    ap.add_argument("--seed-base", type=int, default=100, help="first seed (another gives scenes nobody tuned on)")
    ap.add_argument("--streams", choices=["realsense", "kinect"], help="render through that camera's streams, registered by superpose")
    ap.add_argument("--camera", help="hw-sim render's camera preset (d435 by default; d415-1080p for 1920×1080)")
    ap.add_argument("--bin", help="folder with the superpose binary to evaluate (default: this tree's target/release); hw-sim is always this tree's")
    a = ap.parse_args()
    global SUPERPOSE, NO_VERIFY, STREAMS, ACCEPT, TAG
    TAG = f"_{a.tag}" if a.tag else ""
    NO_VERIFY = a.no_verify
    ACCEPT = a.accept_confidence
    STREAMS = ["--streams", a.streams] if a.streams else []
    if a.camera:
        STREAMS += ["--camera", a.camera]
    if a.bin:
        SUPERPOSE = Path(a.bin) / "superpose"
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    data = shared_data()
    parts = a.parts.split(",")
    for p in parts:
        if p not in GEARS and p not in MESHES:
            sys.exit(f"corpus: unknown part {p!r} (one of {', '.join([*GEARS, *MESHES])})")
    jobs = []
    for p in parts:
        for sc in a.scenarios.split(","):
            if sc not in SCENARIOS:
                sys.exit(f"corpus: unknown scenario {sc!r} (one of {', '.join(SCENARIOS)})")
            for k in range(a.seeds):
                seed = a.seed_base + 17 * k + SCENARIOS.index(sc)
                frames = a.long_frames if sc in LONG else a.frames
                for init in a.inits.split(","):
                    jobs.append((p, sc, seed, init, frames, out, data))
    # Reference states first (one per part, shared by that part's runs).
    if "reference" in a.inits.split(","):
        def enroll(p):
            try:
                enrolled_state(p, out, data)
            except RuntimeError as e:
                print(f"corpus: {e}", file=sys.stderr)
        with cf.ThreadPoolExecutor(a.jobs) as ex:
            list(ex.map(enroll, parts))
    rows, failed = [], []
    with cf.ThreadPoolExecutor(a.jobs) as ex:
        futures = {ex.submit(one, j): j for j in jobs}
        for f in cf.as_completed(futures):
            try:
                rows.append(f.result())
            except Exception as e:  # a failed run is reported, the rest go on
                failed.append(str(e))
            print(f"\rcorpus: {len(rows) + len(failed)}/{len(jobs)} runs", end="", file=sys.stderr)
    print(file=sys.stderr)
    rows.sort(key=lambda r: (r["part"], r["scenario"], r["seed"], r["init"]))
    tuned = [r for r in rows if not r["held_out"]]
    held = [r for r in rows if r["held_out"]]
    cal = {"tuned": calibration(tuned, out, "tuned"), "held_out": calibration(held, out, "held_out")}
    summary = {"runs": rows, "failed": failed, "calibration": cal, "held_out_parts": sorted(HELD_OUT)}
    json.dump(summary, open(out / f"summary{TAG}.json", "w"), indent=1)
    md = ["# Corpus summary", "",
          f"{len(rows)} runs ({len(failed)} failed); held-out parts: {', '.join(sorted(HELD_OUT))}.", "",
          f"Wrong poses (ADD-S > 0.2 d or of nothing): **{sum(r['wrong_pose_frames'] for r in rows)}** in all runs.", ""]
    for tag, sel in [("tuned-on parts", tuned), ("held-out parts", held)]:
        if not sel:
            continue
        md += [f"## {tag}", "", "By scenario:", "", table(sel, "scenario"), "", "By init:", "", table(sel, "init"), "",
               "By part:", "", table(sel, "part"), ""]
    md += [calibration_md(cal["tuned"], "tuned-on parts"), calibration_md(cal["held_out"], "held-out parts")]
    bad = [r for r in rows if r["wrong_pose_frames"] > 0]
    if bad:
        md += ["## Runs with wrong poses", "", "| part | scenario | seed | init | wrong | ADD-S |", "|---|---|---|---|---|---|"]
        md += [f"| {r['part']} | {r['scenario']} | {r['seed']} | {r['init']} | {r['wrong_pose_frames']} | {pct(r['adds'])} |" for r in bad]
    if failed:
        md += ["", "## Failed runs", ""] + [f"- {f}" for f in failed]
    (out / f"summary{TAG}.md").write_text("\n".join(md) + "\n")
    print(f"corpus: {out / f'summary{TAG}.md'}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
