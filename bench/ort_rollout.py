"""onnxruntime peer for `cargo bench --profile dev -p icrl-runtime --bench rollout`.

Runs the same work as one tract rollout on the same file: encode the
demonstration's image, prefill its 52 tokens, encode the query image, feed the
IMG token, then 50 single-token closed-loop steps and the END token, all with
the KV cache (present.* fed back as past_key_values.*). Token values are random:
the cost does not depend on them. Prints the median over 15 rollouts for
onnxruntime's best setting found (graph optimisations on, intra-op threads 1
and 2 tried, the decoder run with only the decoder's outputs requested and an
empty image batch).

Setup (throwaway venv, outside the repo):
    python3 -m venv /tmp/ortenv && /tmp/ortenv/bin/pip install onnxruntime numpy
Run:
    /tmp/ortenv/bin/python bench/ort_rollout.py models/tiny-synthetic/model.onnx
"""
import json
import statistics
import sys
import time

import numpy as np
import onnxruntime as ort


def main(path):
    probe = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    meta = probe.get_modelmeta().custom_metadata_map
    n_layer, n_head, c = int(meta["n_layer"]), int(meta["n_head"]), int(meta["n_embd"])
    s, h = int(meta["image_size"]), int(meta["horizon"])
    hd = c // n_head
    rng = np.random.default_rng(0)
    dec_outputs = ["actions"] + [f"present.{i}.{kv}" for i in range(n_layer) for kv in ("key", "value")]

    def empty_past():
        return {f"past_key_values.{i}.{kv}": np.zeros((1, n_head, 0, hd), np.float32) for i in range(n_layer) for kv in ("key", "value")}

    def run_rollout(sess):
        no_image = np.zeros((0, 1, s, s), np.float32)
        no_tokens = {
            "token_features": np.zeros((1, 0, 7), np.float32),
            "token_is_image": np.zeros((1, 0, 1), np.float32),
            "token_image_embedding": np.zeros((1, 0, c), np.float32),
        }

        def encode(img):
            return sess.run(["image_embedding"], {"image": img, **no_tokens, **empty_past()})[0]

        def decode(feats, is_img, img_emb, past):
            out = sess.run(dec_outputs, {"image": no_image, "token_features": feats, "token_is_image": is_img, "token_image_embedding": img_emb, **past})
            return out[0], {f"past_key_values.{i}.{kv}": out[1 + 2 * i + j] for i in range(n_layer) for j, kv in enumerate(("key", "value"))}

        emb = encode(rng.random((1, 1, s, s), dtype=np.float32))
        t = h + 2
        feats = rng.standard_normal((1, t, 7)).astype(np.float32)
        feats[0, 0] = 0
        is_img = np.zeros((1, t, 1), np.float32)
        is_img[0, 0] = 1
        img_emb = np.zeros((1, t, c), np.float32)
        img_emb[0, 0] = emb[0]
        _, past = decode(feats, is_img, img_emb, empty_past())
        emb = encode(rng.random((1, 1, s, s), dtype=np.float32))
        one_img = np.ones((1, 1, 1), np.float32)
        _, past = decode(np.zeros((1, 1, 7), np.float32), one_img, emb[None], past)
        zero_img = np.zeros((1, 1, 1), np.float32)
        zero_emb = np.zeros((1, 1, c), np.float32)
        for _ in range(h + 1):
            _, past = decode(rng.standard_normal((1, 1, 7)).astype(np.float32), zero_img, zero_emb, past)

    results = {}
    for threads in (1, 2):
        opts = ort.SessionOptions()
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        sess = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
        run_rollout(sess)
        times = []
        for _ in range(15):
            t0 = time.perf_counter()
            run_rollout(sess)
            times.append(time.perf_counter() - t0)
        results[f"intra_op_threads={threads}"] = statistics.median(times) * 1e3
    best = min(results, key=results.get)
    print(json.dumps({"onnxruntime": ort.__version__, "rollout_median_ms": results, "best": best, "best_ms": results[best], "per_step_ms": results[best] / h}, indent=2))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "models/tiny-synthetic/model.onnx")
