#!/usr/bin/env python3
"""Issue 13's side-by-side bench: this crate's tracking ICP and ORB matcher against Open3D's
point-to-plane ICP and OpenCV's ORB pipeline, on the same inputs, in the same run, one thread.

`cargo run --release --example baseline_inputs -- DIR` writes the inputs and prints this
crate's medians; then, here:
- Open3D: `registration_icp` (point-to-plane) of the observed points onto the model's 4000
  samples with their normals, from the same initial pose, the same 12 iterations, the
  correspondence distance of our last iteration (5 % of the diameter; ours starts at 20 % and
  shrinks). It builds its k-d tree of the model in each call (ours is built once per part), so
  the tree's build is timed apart and subtracted as well.
- OpenCV: ORB (FAST + oriented BRIEF, 500 features) detected and described on the frame (the
  reference's described once, as ours is at enrollment; the time with the reference described
  in every call is printed too), brute-force Hamming kNN with the ratio test, RANSAC similarity
  (`estimateAffinePartial2D`, as ours) on the matches.
Prints the medians and the ratios (ours / theirs: below 1 is faster).

Usage: scripts/baselines.py [RUNS] [ROUNDS]   (ROUNDS, default 3: ours and theirs alternate
that many times and each ratio is taken within a round, the report giving the rounds' medians
and the ratios by round; installs open3d, opencv and numpy from PyPI into
.venv-baselines on first use). With SUPERPOSE_BASELINE_BIN=PATH, ours is that build of the
`baseline_inputs` example (another commit's, for an A/B in one hour) instead of `cargo run`.
"""

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parent.parent
VENV = ROOT / ".venv-baselines"
PACKAGES = ["open3d==0.19.0", "opencv-python-headless==4.10.0.84", "numpy"]


def ensure_venv():
    py = VENV / "bin" / "python"
    if sys.executable != str(py):
        ok = py.exists() and subprocess.run(
            [str(py), "-c", "import open3d, cv2, numpy"], capture_output=True
        ).returncode == 0
        if not ok:
            subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
            subprocess.run([str(py), "-m", "pip", "install", "--quiet",
                            "--disable-pip-version-check", *PACKAGES], check=True)
        os.execv(str(py), [str(py), __file__, *sys.argv[1:]])


def median_ms(f, runs):
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        f()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def main():
    ensure_venv()
    import cv2
    import numpy as np
    import open3d as o3d

    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    cv2.setNumThreads(1)
    # Ours and theirs alternate, a round each; a ratio is taken within a round (this machine's
    # speed drifts within minutes), and the report is the rounds' medians.
    each = [measure(runs, cv2, np, o3d) for _ in range(rounds)]
    med = lambda f: statistics.median(f(r) for r in each)
    first = each[0]
    print(json.dumps({
        "ours": {**first["ours"], "icp_ms": med(lambda r: r["ours"]["icp_ms"]),
                 "orb_match_ms": med(lambda r: r["ours"]["orb_match_ms"])},
        "open3d": {**first["open3d"], "icp_ms": round(med(lambda r: r["open3d"]["icp_ms"]), 4),
                   "kdtree_build_ms": round(med(lambda r: r["open3d"]["kdtree_build_ms"]), 4)},
        "opencv": {**first["opencv"],
                   "orb_pipeline_ms": round(med(lambda r: r["opencv"]["orb_pipeline_ms"]), 3),
                   "orb_pipeline_describing_the_reference_too_ms": round(
                       med(lambda r: r["opencv"]["orb_pipeline_describing_the_reference_too_ms"]),
                       3)},
        "rounds": rounds,
        "ratio_icp_ours_over_open3d": round(med(lambda r: r["ratio_icp"]), 3),
        "ratio_icp_ours_over_open3d_without_its_tree_build": round(
            med(lambda r: r["ratio_icp_no_tree"]), 3),
        "ratio_match_ours_over_opencv": round(med(lambda r: r["ratio_match"]), 3),
        "ratio_match_by_round": [round(r["ratio_match"], 3) for r in each],
        "ratio_icp_by_round": [round(r["ratio_icp"], 3) for r in each],
    }, indent=1))


def measure(runs, cv2, np, o3d):
    """One round: ours (the example's medians), then Open3D's and OpenCV's on its inputs."""
    with tempfile.TemporaryDirectory() as tmp:
        bin = os.environ.get("SUPERPOSE_BASELINE_BIN")
        ours_cmd = [bin] if bin else [
            "cargo", "run", "--quiet", "--release", "--example", "baseline_inputs", "--"]
        out = subprocess.run(
            [*ours_cmd, tmp, str(runs)], cwd=ROOT, check=True, capture_output=True, text=True,
        ).stdout
        ours = json.loads(out.strip().splitlines()[-1])
        model = np.loadtxt(Path(tmp) / "model.xyzn")
        observed = np.loadtxt(Path(tmp) / "observed.xyz")
        init = np.loadtxt(Path(tmp) / "init.txt")
        reference = cv2.imread(str(Path(tmp) / "reference.png"), cv2.IMREAD_GRAYSCALE)
        frame = cv2.imread(str(Path(tmp) / "frame.png"), cv2.IMREAD_GRAYSCALE)

    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model[:, :3]))
    target.normals = o3d.utility.Vector3dVector(model[:, 3:])
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(observed))
    # Source (camera frame) onto target (model frame): the inverse of the object-to-camera pose.
    start = np.linalg.inv(init)
    diameter = np.linalg.norm(model[:, :3].max(0) - model[:, :3].min(0))
    dist = 0.05 * diameter
    est = o3d.pipelines.registration.TransformationEstimationPointToPlane()
    crit = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=ours["icp_iterations"])
    reg = o3d.pipelines.registration.registration_icp(source, target, dist, start, est, crit)
    o3d_ms = median_ms(lambda: o3d.pipelines.registration.registration_icp(
        source, target, dist, start, est, crit), runs)
    tree_ms = median_ms(lambda: o3d.geometry.KDTreeFlann(target), runs)

    orb = cv2.ORB_create(nfeatures=500)
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
    ref_mask = (reference < 250).astype(np.uint8) * 255

    def orb_pipeline(described=None):
        k1, d1 = described or orb.detectAndCompute(reference, ref_mask)
        k2, d2 = orb.detectAndCompute(frame, None)
        if d1 is None or d2 is None:
            return 0
        good = [m for m, n in (p for p in matcher.knnMatch(d1, d2, k=2) if len(p) == 2)
                if m.distance < 0.8 * n.distance]
        if len(good) < 3:
            return len(good)
        src = np.float32([k1[m.queryIdx].pt for m in good])
        dst = np.float32([k2[m.trainIdx].pt for m in good])
        _, inl = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC, ransacReprojThreshold=3.0)
        return int(inl.sum()) if inl is not None else 0

    inliers = orb_pipeline()
    cv_both_ms = median_ms(orb_pipeline, min(runs, 50))
    # Ours describes the reference once (at enrollment) and only the frame per call: the same
    # work for OpenCV is the comparison.
    described = orb.detectAndCompute(reference, ref_mask)
    cv_ms = median_ms(lambda: orb_pipeline(described), min(runs, 50))

    return {
        "ours": ours,
        "open3d": {"icp_ms": o3d_ms, "kdtree_build_ms": tree_ms,
                   "fitness": round(reg.fitness, 3), "version": o3d.__version__},
        "opencv": {"orb_pipeline_ms": cv_ms,
                   "orb_pipeline_describing_the_reference_too_ms": cv_both_ms,
                   "ransac_inliers": inliers,
                   "version": cv2.__version__},
        "ratio_icp": ours["icp_ms"] / o3d_ms,
        "ratio_icp_no_tree": ours["icp_ms"] / max(o3d_ms - tree_ms, 1e-6),
        "ratio_match": ours["orb_match_ms"] / cv_ms,
    }


if __name__ == "__main__":
    main()
