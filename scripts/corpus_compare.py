#!/usr/bin/env python3
"""Compares corpora run by scripts/corpus.py (e.g. a baseline build and a change): ADD-S@0.1 d
of the gear parts (hw-sim gears and the IndustReal gear) by scenario, tuned-on and held-out
parts apart, min / median / mean over runs; occlusion over the frames with visibility >= 0.3.
Usage: scripts/corpus_compare.py v6 v8   (reads out/corpus_v6/summary.json, out/corpus_v8/...)"""
import json,sys,statistics as st
from collections import defaultdict
def load(v):
    s=json.load(open(f'out/corpus_{v}/summary.json'))
    return s['runs']
def occl(r):
    # occlusion over frames with visib>=0.3 as previous note: recompute from report
    rep=json.load(open(r['report']))
    fr=[f for f in rep['per_frame'] if (f.get('visib_fract') or 0)>=0.3 and f.get('visib_fract') is not None]
    ok=sum(1 for f in fr if f.get('adds_mm') is not None and f['adds_mm']< 0.1*rep['diameter_mm'])
    return 100*ok/max(1,len(fr))
vs=sys.argv[1:]
tab={}
for v in vs:
    d=defaultdict(list)
    for r in load(v):
        if not r['part'].startswith('g') or r['part'].startswith('g') and False: pass
        if not (r['part'].startswith('g') or r['part']=='industreal_gear'): continue
        a=occl(r) if r['scenario']=='occlusion' else 100*r['adds']
        d[(r['held_out'],r['scenario'])].append(a)
    tab[v]=d
for ho in [False,True]:
    print('held-out' if ho else 'tuned')
    for sc in ["static","slow","fast","noise","occlusion","clutter","out_of_view","long_absence"]:
        print('  %-13s'%sc, '  '.join('%s: n=%d min %.1f med %.1f mean %.1f'%(v,len(tab[v][(ho,sc)]),min(tab[v][(ho,sc)]),st.median(tab[v][(ho,sc)]),st.mean(tab[v][(ho,sc)])) for v in vs if tab[v][(ho,sc)]))
