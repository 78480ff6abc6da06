#!/usr/bin/env python3
"""Replays the verification's thresholds offline over `superpose eval --no-verify` reports
(per-frame evidence of every pose found): how many right poses each threshold set would
refuse and which wrong or off ones it would let through, by scenario. A first-order picture
for choosing thresholds (a refusal also changes what the pipeline does next, which only a
real run shows). Usage: scripts/gate_sim.py [--register k=v,..] [--track k=v,..] REPORT.json...
(keys: min_rim, max_free, min_cov, min_iou, max_ratio, max_spill, max_spill_standing, max_seamless, max_front, max_free_off_edges, min_on_edges)"""
import json
import sys
from collections import Counter

REGISTER = dict(min_rim=0.7, max_free=0.07, min_cov=0.25, min_iou=0.4, max_ratio=1.15, max_spill=0.6, max_spill_standing=0.45, max_seamless=0.15, max_front=0.3, max_free_off_edges=0.15, min_on_edges=0.5)
TRACK = dict(min_rim=0.45, max_free=0.25, min_cov=0.25, min_iou=0.45, max_ratio=float("inf"), max_spill=0.72, max_spill_standing=0.45, max_seamless=1.0, max_front=1.0, max_free_off_edges=0.15, min_on_edges=0.5)


def refusal(e, t, segmented=True):
    cov = e["support"] / max(1, e["rendered"])
    free = e["behind"] / max(1, e["support"] + e["behind"])
    rim = e["rim_support"] / max(1, e["rim_support"] + e["rim_behind"])
    spill = e["ring_spill"] / max(1, e["ring"])
    if segmented and e["mask_iou"] is None:
        return "no_segment"
    if cov < t["min_cov"]:
        return "coverage"
    if e["front"] / max(1, e["rendered"]) > t["max_front"]:
        return "front"
    if free > t["max_free"]:
        return "free_space"
    # Evidence from before the colour edges has no open rim count: no say.
    if "rim_open" in e and free > t["max_free_off_edges"] and e["rim_edge"] / max(1, e["rim_open"]) < t["min_on_edges"]:
        return "off_edges"
    if e["mask_iou"] is not None and e["mask_iou"] < t["min_iou"]:
        return "mask"
    if e["mask_ratio"] is not None and e["mask_ratio"] > t["max_ratio"]:
        return "overflow"
    if rim < t["min_rim"]:
        return "rim"
    # Evidence from before the `standing` flag: standing when ring pixels lay on the plane.
    standing = e.get("standing", e["ring_on_support"] > 0)
    if spill > (min(t["max_spill"], t["max_spill_standing"]) if standing else t["max_spill"]):
        return "spill"
    # Evidence from before the colour edges: no seamless count; from before the outline slack:
    # the seam layer is the ring.
    if e.get("ring_seamless", 0) / max(1, e.get("seam", e["ring"])) > t["max_seamless"]:
        return "seamless"
    return None


def main(args):
    paths = []
    it = iter(args)
    for a in it:
        if a in ("--register", "--track"):
            t = REGISTER if a == "--register" else TRACK
            for kv in next(it).split(","):
                k, v = kv.split("=")
                t[k] = float(v)
        else:
            paths.append(a)
    refused_right, passed_bad, kept = Counter(), Counter(), Counter()
    for p in paths:
        run = p.split("/")[-2]
        scenario = next((s for s in ["static", "slow", "fast", "noise", "occlusion", "clutter", "out_of_view", "long_absence"] if f"_{s}_" in run), "?")
        segmented = "gt-mask" not in p
        for f in json.load(open(p))["per_frame"]:
            e, truth = f.get("evidence"), f.get("truth")
            if not e or not truth:
                continue
            t = TRACK if f["event"] == "tracked" else REGISTER
            r = refusal(e, t, segmented)
            if truth == "right":
                kept[scenario, r is None] += 1
                if r:
                    refused_right[scenario, r] += 1
            elif r is None:
                passed_bad[run, truth] += 1
    print("right poses kept, by scenario:")
    for s in sorted({k[0] for k in kept}):
        k, n = kept[s, True], kept[s, True] + kept[s, False]
        print(f"  {s:13s} {k}/{n} = {100 * k / max(1, n):.1f} %")
    print("right poses refused, by scenario and check:", dict(refused_right.most_common(20)))
    print("off or wrong poses that would pass:", dict(passed_bad))


if __name__ == "__main__":
    main(sys.argv[1:])
