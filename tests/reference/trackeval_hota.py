"""Reference HOTA from TrackEval 1.3.0 (the `trackeval` package) for two frame,id,x,y,z CSVs.

Usage: python3 trackeval_hota.py GT.csv TRACKS.csv THRESHOLD_M
Prints one JSON object: HOTA, DetA, AssA, LocA, DetRe, DetPr, AssRe, AssPr, each the mean
over TrackEval's 19 localisation levels, as TrackEval reports them. TrackEval's own metric
class does the work (`trackeval.metrics.HOTA().eval_sequence`); this script only builds
its input: per frame the gt and tracker ids (0-based, in order of first appearance) and
the similarity max(0, 1 - d / threshold), d the ground-plane (x, y) distance in metres.
"""
import contextlib
import csv
import io
import json
import math
import sys

import numpy as np

with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    import trackeval  # prints notes about optional datasets it cannot load


def read(path):
    frames = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            frames.setdefault(int(row["frame"]), {})[int(row["id"])] = (float(row["x"]), float(row["y"]))
    return frames


def main():
    gt, tr, threshold = read(sys.argv[1]), read(sys.argv[2]), float(sys.argv[3])
    gt_index, tr_index = {}, {}
    data = {"gt_ids": [], "tracker_ids": [], "similarity_scores": []}
    for frame in sorted(set(gt) | set(tr)):
        o, h = gt.get(frame, {}), tr.get(frame, {})
        oids, hids = sorted(o), sorted(h)
        sim = np.zeros((len(oids), len(hids)))
        for i, oid in enumerate(oids):
            for j, hid in enumerate(hids):
                d = math.hypot(o[oid][0] - h[hid][0], o[oid][1] - h[hid][1])
                sim[i, j] = max(0.0, 1.0 - d / threshold)
        data["gt_ids"].append(np.array([gt_index.setdefault(i, len(gt_index)) for i in oids], dtype=int))
        data["tracker_ids"].append(np.array([tr_index.setdefault(i, len(tr_index)) for i in hids], dtype=int))
        data["similarity_scores"].append(sim)
    data["num_gt_ids"], data["num_tracker_ids"] = len(gt_index), len(tr_index)
    data["num_gt_dets"] = sum(len(x) for x in data["gt_ids"])
    data["num_tracker_dets"] = sum(len(x) for x in data["tracker_ids"])
    data["num_timesteps"] = len(data["gt_ids"])
    res = trackeval.metrics.HOTA().eval_sequence(data)
    names = ["HOTA", "DetA", "AssA", "LocA", "DetRe", "DetPr", "AssRe", "AssPr"]
    print(json.dumps({n.lower(): float(np.mean(res[n])) for n in names}))


main()
