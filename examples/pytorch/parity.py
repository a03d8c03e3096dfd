"""Is the PyTorch model the candle model? Loads a candle-trained export's
weights (its initializers carry candle's parameter names) into
`icrl_torch.Icrl`, runs the contract graph on the export's own backend-test
inputs and compares with the outputs candle recorded there; then checks
that the training forward (whole sequences) and the cached contract graph
agree on a training batch.

    python examples/pytorch/parity.py models/tiny-synthetic

Prints the worst relative error of each comparison (max |a - b| / max |b|)
and exits 1 if one exceeds 1e-4.
"""

import glob
import json
import os
import sys

import numpy as np
import onnx
import torch
from onnx import numpy_helper

import icrl
import icrl_torch as it


def torch_name(name, cfg):
    """The torch parameter of a candle parameter name (None: a constant)."""
    parts = name.split(".")
    if parts[0] == "enc" and parts[1] == "stages":
        # candle: stages.{i}.down / stages.{i}.blocks.{j}.conv{k}; torch's
        # Sequential holds per stage [down, ReLU, blocks...].
        i = int(parts[2])
        base = sum(2 + n for n in cfg["encoder"]["blocks_per_stage"][:i])
        if parts[3] == "down":
            return f"enc.stages.{base}.{parts[4]}"
        j = int(parts[4])
        return f"enc.stages.{base + 2 + j}.{parts[5]}.{parts[6]}"
    if name == "wpe.weight":
        return "wpe"
    return name.replace("mlp.c_fc", "mlp.0").replace("mlp.c_proj", "mlp.2")


def load_candle(folder):
    proto = onnx.load(os.path.join(folder, "model.onnx"))
    meta = {p.key: p.value for p in proto.metadata_props}
    cfg = json.loads(meta["config"])
    model = it.Icrl(cfg, sdpa=False)
    params = dict(model.named_parameters())
    loaded = 0
    with torch.no_grad():
        for t in proto.graph.initializer:
            name = torch_name(t.name, cfg)
            if name in params:
                params[name].copy_(torch.from_numpy(numpy_helper.to_array(t).copy()))
                loaded += 1
    assert loaded == len(params), f"{loaded} of {len(params)} parameters found in the export"
    return model.eval(), cfg


def rel(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-12))


def main():
    folder = sys.argv[1] if len(sys.argv) > 1 else "models/tiny-synthetic"
    model, cfg = load_candle(folder)
    graph = it.ContractGraph(model).eval()
    inputs, outputs = it.io_names(cfg["model"]["n_layer"])
    set_dir = os.path.join(folder, "test_data_set_0")
    read = lambda p: (lambda t: (t.name, numpy_helper.to_array(t)))(onnx.load_tensor(p))
    given = dict(read(p) for p in sorted(glob.glob(os.path.join(set_dir, "input_*.pb"))))
    wanted = dict(read(p) for p in sorted(glob.glob(os.path.join(set_dir, "output_*.pb"))))
    with torch.no_grad():
        got = graph(*[torch.from_numpy(given[n].copy()) for n in inputs])
    worst = {name: rel(t.numpy(), wanted[name]) for name, t in zip(outputs, got) if name in wanted}
    print(f"{folder}: the contract graph in PyTorch against candle's recorded outputs:")
    for name, e in worst.items():
        print(f"  {name:<24} {e:.2e}")

    # The training forward against the cached graph, on one batch of the
    # model's own training data: the whole sequence as one decoder pass.
    # (A model trained on its own trials: the expert's trials are the same shapes.)
    data = json.loads(json.dumps(cfg["data"]))
    data["sequence"]["trial_policy"] = "expert"
    b = next(icrl.data.sequences(data, 0))
    images, steps = torch.from_numpy(b["images"][:2]), torch.from_numpy(b["steps"][:2])
    bsz, k, h1, _ = steps.shape
    c = cfg["model"]["n_embd"]
    hd = c // cfg["model"]["n_head"]
    with torch.no_grad():
        train_out = model(images, steps)  # (B, K, H, 3)
        emb = graph.encode(images.reshape(bsz * k, 1, *images.shape[2:])).reshape(bsz, k, c)
        feats = torch.cat([torch.zeros(bsz, k, 1, it.OBS_DIM), steps], 2).reshape(bsz, k * (h1 + 1), it.OBS_DIM)
        is_img = torch.zeros(bsz, k, h1 + 1, 1)
        is_img[:, :, 0] = 1.0
        img_emb = torch.zeros(bsz, k, h1 + 1, c)
        img_emb[:, :, 0] = emb
        empty = [torch.zeros(bsz, cfg["model"]["n_head"], 0, hd) for _ in range(2 * cfg["model"]["n_layer"])]
        actions = graph(images[:, 0:1].reshape(bsz, 1, *images.shape[2:]), feats, is_img.reshape(bsz, -1, 1),
                        img_emb.reshape(bsz, -1, c), *empty)[1]
        cached = actions.reshape(bsz, k, h1 + 1, 3)[:, :, 1:h1]
    e = rel(train_out.numpy(), cached.numpy())
    print(f"  training forward against the contract graph on a training batch: {e:.2e}")
    worst["training forward"] = e
    sys.exit(1 if max(worst.values()) > 1e-4 else 0)


if __name__ == "__main__":
    main()
