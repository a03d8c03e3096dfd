"""Train the tiny ICRL policy in PyTorch on the project's own data, export it
to the ONNX contract, and score it as the candle-trained models are scored.

    python examples/pytorch/train.py --config trainer/configs/tiny.toml --seed 0 --out runs/torch-tiny-seed0

What it does, in order:

1. resolves the preset with `icrl-train --print-config` (every default
   filled in, as the candle trainer would run it);
2. trains `icrl_torch.Icrl` on `icrl.data.sequences(config["data"], seed)`
   (through the `IterableDataset` of dataset.py): the byte-identical batches
   `icrl-train` draws for that seed, with the
   trainer's objective (masked MSE), initialisation, AdamW (decay on
   matrices, betas, epsilon), gradient clipping and warmup-then-cosine
   learning rate;
3. exports `model.onnx` under docs/onnx-contract.md (`torch.onnx.export`,
   opset 17, the contract's names and metadata), with `test_data_set_0/`
   recorded from PyTorch's own outputs, and seals it (`icrl-run seal`);
4. unless `--no-eval`: `icrl-run eval --json` on the sweeps' tasks (200 of
   seed 7, held out and training) into `summary.json` (with the host, the
   versions and the wall time; `--summary FILE` copies it), then `icrl-run
   bless` (the gate's record, 200 tasks of seed 1) and `icrl-run check`,
   which replays the data set in tract against PyTorch's outputs (within
   1e-4) and re-evaluates.

Needs torch, numpy and onnx in this Python, the `icrl` package importable
(python/README.md), and the workspace's binaries (`cargo build --workspace
--bins`; found on PATH, in $ICRL_BIN_DIR, or in target/debug).
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
import tomllib

import numpy as np
import torch

import icrl
import icrl_torch as it
from dataset import IcrlSequences

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")


def binary(name):
    """A workspace binary: $ICRL_BIN_DIR, then PATH, then target/debug."""
    for d in (os.environ.get("ICRL_BIN_DIR"),):
        if d and os.path.exists(os.path.join(d, name)):
            return os.path.join(d, name)
    found = shutil.which(name)
    if found:
        return found
    local = os.path.join(ROOT, "target", "debug", name)
    if os.path.exists(local):
        return local
    sys.exit(f"error: {name} not found: build it with `cargo build --workspace --bins` or set ICRL_BIN_DIR")


def resolved_config(preset, seed, steps, name):
    """The preset with every default filled in, as `icrl-train` would run it."""
    sets = ["--set", f"seed={seed}", "--set", f"name={json.dumps(name)}"]
    if steps is not None:
        sets += ["--set", f"steps={steps}"]
    out = subprocess.run(
        [binary("icrl-train"), "--config", preset, "--print-config", *sets],
        check=True, capture_output=True, text=True,
    ).stdout
    return tomllib.loads(out)


def train(cfg, seed, threads):
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    model = it.Icrl(cfg, sdpa=True)
    it.init_like_candle(model, cfg["model"]["n_layer"])
    opt = it.adamw(model, cfg["optim"])
    # One process: the batches icrl-train draws for this seed, byte for byte.
    data = iter(torch.utils.data.DataLoader(IcrlSequences(cfg["data"], seed), batch_size=None))
    total, clip = cfg["steps"], cfg["optim"]["grad_clip"]
    t0 = last = time.monotonic()
    for step in range(total):
        for g in opt.param_groups:
            g["lr"] = it.lr_at(cfg["optim"], step, total)
        b = next(data)
        pred = model(b["images"], b["steps"])
        loss = it.masked_mse(pred, b["targets"], b["mask"])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), clip)
        opt.step()
        now = time.monotonic()
        if step == 0 or step + 1 == total or now - last >= 30:
            last = now
            rate = (step + 1) / max(now - t0, 1e-9)
            print(
                f"step {step + 1}/{total}  loss {loss.item():.5f}  lr {opt.param_groups[0]['lr']:.2e}  "
                f"{rate:.1f} steps/s  {(total - step - 1) / rate:.0f} s left",
                file=sys.stderr, flush=True,
            )
    return model, time.monotonic() - t0


def metadata(cfg, seed):
    """The contract's metadata_props (docs/onnx-contract.md, "Metadata")."""
    m, env, seq = cfg["model"], cfg["data"]["env"], cfg["data"]["sequence"]
    return {
        "format": "icrl-onnx",
        "format_version": 1,
        "kind": "icrl-policy",
        "horizon": env["horizon"],
        "image_size": env["image_size"],
        "obs_layout": json.dumps(list(icrl._icrl.OBS_LAYOUT), separators=(",", ":")),
        "action_layout": json.dumps(["x", "y", "lift"], separators=(",", ":")),
        "episodes": seq["episodes"],
        "token_order": "per episode: IMG (image_tokens of them), o_1..o_H, END; step tokens o_t predict a_t",
        "image_tokens": 1,
        "n_layer": m["n_layer"],
        "n_head": m["n_head"],
        "n_embd": m["n_embd"],
        "head_dim": m["n_embd"] // m["n_head"],
        "block_size": m["block_size"],
        "action_head": "linear",
        "pairing": seq["pairing"],
        "dynamics_input": "false",
        "source": cfg["data"]["corpus"]["source"],
        "n_tasks": cfg["data"]["n"],
        "seed": seed,
        "step": cfg["steps"],
        "name": cfg["name"],
        "config": json.dumps(cfg, separators=(",", ":")),
    }


def write_data_set(model, cfg, seed, folder):
    """test_data_set_0/: a held-out sequence's first 10 tokens cached, the
    next 3 fed with the cache, and PyTorch's outputs for them (the layout of
    the ONNX backend tests; the runtime's check replays it in tract)."""
    import onnx
    from onnx import numpy_helper

    data = icrl.data.sequences(cfg["data"], seed + 1_000_003)
    b = next(data)
    image = torch.from_numpy(b["images"][:1, 0:1])  # (1, 1, S, S)
    steps = torch.from_numpy(b["steps"][:1, 0])  # (1, H + 1, 7)
    graph = it.ContractGraph(model).eval()
    c, n_layer = cfg["model"]["n_embd"], cfg["model"]["n_layer"]
    hd = c // cfg["model"]["n_head"]
    inputs, outputs = it.io_names(n_layer)
    with torch.no_grad():
        emb = graph.encode(image)
        # The prefix: the IMG token and 9 step tokens, from an empty cache.
        feats = torch.cat([torch.zeros(1, 1, it.OBS_DIM), steps[:, :9]], 1)
        is_img = torch.zeros(1, 10, 1)
        is_img[0, 0, 0] = 1.0
        img_emb = torch.zeros(1, 10, c)
        img_emb[0, 0] = emb[0]
        empty = [torch.zeros(1, cfg["model"]["n_head"], 0, hd) for _ in range(2 * n_layer)]
        past = graph(image, feats, is_img, img_emb, *empty)[2:]
        args = (image, steps[:, 9:12], torch.zeros(1, 3, 1), torch.zeros(1, 3, c), *past)
        outs = graph(*args)
    tmp = folder + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    for prefix, names, tensors in (("input", inputs, args), ("output", outputs, outs)):
        for i, (name, t) in enumerate(zip(names, tensors)):
            proto = numpy_helper.from_array(np.ascontiguousarray(t.numpy(), dtype=np.float32), name)
            with open(os.path.join(tmp, f"{prefix}_{i}.pb"), "wb") as f:
                f.write(proto.SerializeToString())
    shutil.rmtree(folder, ignore_errors=True)
    os.replace(tmp, folder)
    assert onnx  # the package is what wrote the tensors


def run(*cmd):
    """Runs a workspace binary; its own error message and exit code on failure."""
    print("+", " ".join(cmd), file=sys.stderr, flush=True)
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        sys.stderr.write(done.stderr)
        sys.exit(done.returncode)
    return done.stdout


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=os.path.join(ROOT, "trainer", "configs", "tiny.toml"), help="a preset of trainer/configs")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, help="optimiser steps; default: the preset's")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--name", help="the model's name in its file; default: torch-<preset>-seed<seed>")
    ap.add_argument("--out", required=True, help="a new folder for model.onnx, its data set and reports")
    ap.add_argument("--no-eval", action="store_true", help="stop after the sealed export")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    ap.add_argument("--summary", help="also write the run's summary (figures, host, versions) to this file")
    ap.add_argument("--eval-only", action="store_true", help="score an --out this script trained before, and write its summary")
    a = ap.parse_args()
    if a.eval_only:
        evaluate(a.out, a.summary)
        return
    if os.path.exists(a.out) and os.listdir(a.out) and not a.overwrite:
        sys.exit(f"error: {a.out} exists and is not empty: choose another --out or pass --overwrite")
    os.makedirs(a.out, exist_ok=True)
    preset = os.path.splitext(os.path.basename(a.config))[0]
    name = a.name or f"torch-{preset}-seed{a.seed}"
    cfg = resolved_config(a.config, a.seed, a.steps, name)
    if cfg.get("kind", "icrl") != "icrl" or cfg["data"]["sequence"].get("context", "demonstrations") != "demonstrations":
        sys.exit("error: this example trains the demonstrations context of an ICRL preset")
    print(f"{name}: torch {torch.__version__}, {cfg['steps']} steps, batch {cfg['data']['batch_size']}, "
          f"{a.threads} thread(s), ATen {torch.backends.cpu.get_cpu_capability()}", file=sys.stderr)
    model, train_s = train(cfg, a.seed, a.threads)
    onnx_path = os.path.join(a.out, "model.onnx")
    it.export_onnx(model, cfg, onnx_path + ".tmp", metadata(cfg, a.seed))
    os.replace(onnx_path + ".tmp", onnx_path)
    write_data_set(model, cfg, a.seed, os.path.join(a.out, "test_data_set_0"))
    run(binary("icrl-run"), "seal", onnx_path)
    record = {"name": name, "seed": a.seed, "steps": cfg["steps"], "train_s": train_s,
              "torch": torch.__version__, "threads": a.threads, "aten_isa": torch.backends.cpu.get_cpu_capability()}
    with open(os.path.join(a.out, "train.json"), "w") as f:
        json.dump(record, f, indent=2)
    print(f"wrote {onnx_path} ({train_s:.0f} s of training)", file=sys.stderr)
    if a.no_eval:
        return
    evaluate(a.out, a.summary)


def cpu_name():
    info = open("/proc/cpuinfo").read().split("\n\n")[0]
    fields = dict(l.split(":", 1) for l in info.splitlines() if ":" in l)
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    return f'{fields.get("model name", "?")} (family {fields.get("cpu family")} model {fields.get("model")})'


def evaluate(out, summary_path):
    """Scores `out/model.onnx` as the sweeps score their points (200 tasks
    of seed 7, held out and training), records the gate's `eval.json`,
    runs the gate, and writes `summary.json` (and `summary_path`)."""
    onnx_path = os.path.join(out, "model.onnx")
    evals = {}
    for split in ("test", "train"):
        report = run(binary("icrl-run"), "eval", "--model", onnx_path, "--split", split, "--tasks", "200", "--seed", "7", "--json")
        evals[split] = json.loads(report)
    run(binary("icrl-run"), "bless", out)
    print(run(binary("icrl-run"), "check", out), file=sys.stderr)
    with open(os.path.join(out, "train.json")) as f:
        record = json.load(f)
    summary = {"format": "icrl-pytorch-peer", "version": 1, **record, "cpu": cpu_name(), "evals": evals}
    text = json.dumps(summary, indent=1) + "\n"
    for path in filter(None, (os.path.join(out, "summary.json"), summary_path)):
        with open(path + ".tmp", "w") as f:
            f.write(text)
        os.replace(path + ".tmp", path)
    row = evals["test"]["rows"][0]
    print(json.dumps({"name": record["name"], "one_shot": row["one_shot"], "zero_shot": row["zero_shot"], "train_s": record["train_s"]}))


if __name__ == "__main__":
    main()
