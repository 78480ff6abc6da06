#!/usr/bin/env python3
"""Pools the per-frame evidence of published and refused poses (`superpose eval` reports) by truth (right,
off, wrong) and prints quantiles of each verification feature: what tells a wrong pose from a
right one, measured on a corpus. Usage: scripts/evidence_stats.py REPORT.json... """
import json
import sys

FEATURES = {
    "coverage": lambda f, e: e["support"] / max(1, e["rendered"]),
    "free_space": lambda f, e: e["behind"] / max(1, e["support"] + e["behind"]),
    "rim_agreement": lambda f, e: e["rim_support"] / max(1, e["rim_support"] + e["rim_behind"]),
    "spill": lambda f, e: e.get("ring_spill", 0) / max(1, e.get("ring", 0)),
    "seamless": lambda f, e: e["ring_seamless"] / max(1, e.get("seam", e["ring"])) if "ring_seamless" in e else None,
    "edge_agreement": lambda f, e: e["rim_edge"] / max(1, e["rim_open"]) if "rim_open" in e else None,
    "front": lambda f, e: e["front"] / max(1, e["rendered"]),
    "mask_iou": lambda f, e: e["mask_iou"],
    "mask_ratio": lambda f, e: e["mask_ratio"],
    "rendered": lambda f, e: e["rendered"],
}


def quantiles(v):
    v = sorted(x for x in v if x is not None)
    if not v:
        return "-"
    q = lambda p: v[min(len(v) - 1, int(p * (len(v) - 1) + 0.5))]
    return f"n={len(v):5d} min {v[0]:.3f} p1 {q(0.01):.3f} p5 {q(0.05):.3f} p50 {q(0.5):.3f} p95 {q(0.95):.3f} max {v[-1]:.3f}"


def main(paths):
    pooled = {}
    for p in paths:
        for f in json.load(open(p))["per_frame"]:
            e, t = f.get("evidence"), f.get("truth") or f.get("refused_truth")
            if e is None or t is None:
                continue
            for name, get in FEATURES.items():
                pooled.setdefault(name, {}).setdefault(t, []).append(get(f, e))
    for name, by in pooled.items():
        print(name)
        for t in ["right", "off", "wrong"]:
            print(f"  {t:5s} {quantiles(by.get(t, []))}")


if __name__ == "__main__":
    main(sys.argv[1:])
