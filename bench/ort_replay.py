"""Replays a model folder's ONNX backend-test data set in onnxruntime.

DESIGN section 5 asks that every exported file run the same in tract,
candle-onnx and onnxruntime. The trainer checks tract and candle-onnx at every
checkpoint; this script checks onnxruntime on the shipped models (ICRL or MAML:
it feeds `test_data_set_0/input_*.pb` by name and compares every recorded
`output_*.pb`), printing the worst relative error `max |a - b| / max |b|` per
output and failing above 1e-4.

Setup (throwaway venv, outside the repo):
    python3 -m venv /tmp/ortenv && /tmp/ortenv/bin/pip install onnxruntime onnx numpy
Run:
    /tmp/ortenv/bin/python bench/ort_replay.py models/tiny-synthetic models/maml-tiny-synthetic
"""
import glob
import os
import sys

import numpy as np
import onnx
import onnx.numpy_helper
import onnxruntime as ort


def load(paths):
    out = []
    for p in sorted(paths, key=lambda q: int(q.rsplit("_", 1)[1].split(".")[0])):
        t = onnx.TensorProto()
        with open(p, "rb") as f:
            t.ParseFromString(f.read())
        out.append((t.name, onnx.numpy_helper.to_array(t)))
    return out


def replay(folder):
    sess = ort.InferenceSession(os.path.join(folder, "model.onnx"), providers=["CPUExecutionProvider"])
    ins = load(glob.glob(os.path.join(folder, "test_data_set_0", "input_*.pb")))
    want = load(glob.glob(os.path.join(folder, "test_data_set_0", "output_*.pb")))
    names = [o for o, _ in want]
    got = sess.run(names, {n: v for n, v in ins})
    worst = 0.0
    for (name, w), g in zip(want, got):
        err = float(np.max(np.abs(g - w)) / max(float(np.max(np.abs(w))), 1e-6)) if w.size else 0.0
        worst = max(worst, err)
    kind = sess.get_modelmeta().custom_metadata_map.get("kind")
    print(f"{folder} ({kind}): {len(names)} outputs, worst relative error {worst:.2e}")
    return worst


if __name__ == "__main__":
    bad = [f for f in sys.argv[1:] if replay(f) > 1e-4]
    sys.exit(1 if bad else 0)
