"""Reference scores from py-motmetrics 1.4.0 for two frame,id,x,y,z CSV files.

Usage: python3 motmetrics_eval.py GT.csv TRACKS.csv THRESHOLD_M
Prints one JSON object. Distances are ground-plane (x, y) Euclidean, pairs farther than
the threshold are NaN (not matchable); ids are passed sorted, frame by frame over the
union of frames, exactly as cuetrack feeds its own accumulator.
"""
import csv
import json
import math
import sys

import motmetrics as mm
import numpy as np


def read(path):
    frames = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            frames.setdefault(int(row["frame"]), {})[int(row["id"])] = (float(row["x"]), float(row["y"]))
    return frames


def main():
    gt, tr, threshold = read(sys.argv[1]), read(sys.argv[2]), float(sys.argv[3])
    acc = mm.MOTAccumulator(auto_id=False)
    for frame in sorted(set(gt) | set(tr)):
        o = gt.get(frame, {})
        h = tr.get(frame, {})
        oids, hids = sorted(o), sorted(h)
        d = np.full((len(oids), len(hids)), np.nan)
        for i, oid in enumerate(oids):
            for j, hid in enumerate(hids):
                dx, dy = o[oid][0] - h[hid][0], o[oid][1] - h[hid][1]
                d2 = dx * dx + dy * dy
                if d2 <= threshold * threshold:
                    d[i, j] = math.sqrt(d2)
        acc.update(oids, hids, d, frameid=frame)
    names = ["mota", "motp", "idf1", "idp", "idr", "precision", "recall", "num_switches",
             "num_fragmentations", "num_false_positives", "num_misses", "num_matches",
             "num_objects", "num_predictions", "mostly_tracked", "partially_tracked", "mostly_lost",
             "num_unique_objects", "idtp", "idfp", "idfn", "num_detections"]
    summary = mm.metrics.create().compute(acc, metrics=names, name="x")
    out = {}
    for n in names:
        v = summary[n].iloc[0]
        v = float(v) if not isinstance(v, (int, np.integer)) else int(v)
        out[n] = None if isinstance(v, float) and math.isnan(v) else v
    print(json.dumps(out))


main()
