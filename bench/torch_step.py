"""PyTorch reference of one ICRL training step.

The same model as trainer/src/model.rs and trainer/src/encoder.rs
(examples/pytorch/icrl_torch.py), built from the resolved config that
`icrl-train --config PRESET --print-config` prints.
One step = forward over a batch of B sequences of K episodes, masked MSE,
backward, gradient clipping by norm, AdamW: exactly what the Rust bench
`cargo bench --profile dev -p icrl-trainer --bench train_step` times.
Inputs are random tensors of the batch's shapes (the work does not depend on
the values). Attention runs both as written out (the Rust model's
formulation) and through F.scaled_dot_product_attention (what a PyTorch user
would write); the faster one is the reference.

Run: bench/step_vs_torch.sh (both benches side by side), or
  python bench/torch_step.py --config resolved.toml --threads 2
Prints one `RESULT <preset> <mode> <median ms> ...` line per attention mode.
"""

import argparse
import os
import sys
import time
import tomllib

import torch

# The model is the PyTorch example's (examples/pytorch/icrl_torch.py), so
# that the benchmarked step and the trained peer are one model.
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "examples", "pytorch"))
from icrl_torch import ACTION_DIM, OBS_DIM, Icrl  # noqa: E402


def sync(device):
    """Waits for the device's queued work (a no-op on the CPU)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def bench(cfg, sdpa, rounds, device):
    torch.manual_seed(0)
    model = Icrl(cfg, sdpa).to(device)
    o = cfg["optim"]
    opt = torch.optim.AdamW(model.parameters(), lr=o["lr"], weight_decay=o["weight_decay"])
    d = cfg["data"]
    b, k, h, s = d["batch_size"], d["sequence"]["episodes"], d["env"]["horizon"], d["env"]["image_size"]
    images = torch.rand(b, k, s, s, device=device)
    steps = torch.randn(b, k, h + 1, OBS_DIM, device=device)
    targets, mask = torch.randn(b, k, h, ACTION_DIM, device=device), torch.ones(b, k, h, device=device)
    times = []
    for r in range(rounds + 1):
        sync(device)
        t0 = time.perf_counter()
        pred = model(images, steps)
        loss = (((pred - targets) ** 2) * mask.unsqueeze(-1)).sum() / (mask.sum() * ACTION_DIM)
        loss.item()
        t1 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        t2 = time.perf_counter()
        torch.nn.utils.clip_grad_norm_(model.parameters(), o["grad_clip"])
        opt.step()
        sync(device)
        t3 = time.perf_counter()
        if r > 0:  # round 0 warms up
            times.append((t3 - t0, t1 - t0, t2 - t1, t3 - t2))
    times.sort()
    return times[len(times) // 2], sum(p.numel() for p in model.parameters())


def forward_backward_medians(f, clear_grads, rounds):
    """Median forward (loss sum(f()^2) read back) and backward seconds of `rounds` passes after one warm-up."""
    times = []
    for r in range(rounds + 1):
        t0 = time.perf_counter()
        loss = (f() ** 2).sum()
        loss.item()
        t1 = time.perf_counter()
        clear_grads()
        loss.backward()
        t2 = time.perf_counter()
        if r > 0:
            times.append((t1 - t0, t2 - t1))
    return sorted(t[0] for t in times)[len(times) // 2], sorted(t[1] for t in times)[len(times) // 2]


def parts(cfg, rounds):
    """Encoder and decoder forward / backward medians, as trainer/examples/step_parts.rs times them."""
    torch.manual_seed(0)
    model = Icrl(cfg, True)
    d, c = cfg["data"], cfg["model"]["n_embd"]
    b, k, h, s = d["batch_size"], d["sequence"]["episodes"], d["env"]["horizon"], d["env"]["image_size"]
    images = torch.rand(b * k, 1, s, s)
    tokens = torch.randn(b, k * (h + 2), c)

    def decoder(x):
        x = x + model.wpe[: x.shape[1]]
        for blk in model.h:
            x = blk(x)
        return model.head(model.ln_f(x))

    out = {}
    for name, f in (("encoder", lambda: model.enc(images)), ("decoder", lambda: decoder(tokens))):
        fw, bw = forward_backward_medians(f, lambda: model.zero_grad(set_to_none=True), rounds)
        out[name] = (fw * 1e3, bw * 1e3)
    (ef, eb), (df, db) = out["encoder"], out["decoder"]
    print(f"{cfg['name']} (torch): encoder forward {ef:.1f} ms, backward {eb:.1f} ms | decoder forward {df:.1f} ms, backward {db:.1f} ms (median of {rounds})")


def dense(cfg, rounds):
    """The decoder block's four linear layers, forward and backward, as step_parts.rs's `dense` part times them."""
    torch.manual_seed(0)
    d, c = cfg["data"], cfg["model"]["n_embd"]
    rows = d["batch_size"] * d["sequence"]["episodes"] * (d["env"]["horizon"] + 2)
    for name, cin, cout in (("qkv", c, 3 * c), ("proj", c, c), ("fc", c, 4 * c), ("fc-proj", 4 * c, c)):
        x = torch.randn(rows, cin, requires_grad=True)
        w = (0.1 * torch.randn(cout, cin)).requires_grad_()
        b = torch.zeros(cout, requires_grad=True)
        def clear(x=x, w=w, b=b):
            x.grad = w.grad = b.grad = None

        fw, bw = forward_backward_medians(lambda: torch.nn.functional.linear(x, w, b), clear, rounds)
        flop = 2.0 * rows * cin * cout
        print(
            f"{cfg['name']} (torch): dense {name} {rows}x{cin} -> {cout}: forward {fw * 1e3:.2f} ms ({flop / fw / 1e9:.0f} GFLOP/s), "
            f"backward {bw * 1e3:.2f} ms ({2 * flop / bw / 1e9:.0f} GFLOP/s) (median of {rounds})"
        )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", required=True, help="resolved TOML from icrl-train --print-config")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--parts", action="store_true", help="time the encoder and the decoder separately (as step_parts.rs)")
    ap.add_argument("--dense", action="store_true", help="time the decoder block's linear layers (as step_parts.rs's `dense`)")
    ap.add_argument("--device", default="cpu", help="cpu or cuda[:N] (the training step only)")
    a = ap.parse_args()
    device = torch.device(a.device)
    torch.set_num_threads(a.threads)
    # The ISA PyTorch's kernels dispatch to (ATEN_CPU_CAPABILITY caps it; oneDNN's
    # convolutions and GEMMs follow ONEDNN_MAX_CPU_ISA).
    cap = torch.backends.cpu.get_cpu_capability()
    print(f"torch {torch.__version__}: ATen CPU capability {cap}, ONEDNN_MAX_CPU_ISA={os.environ.get('ONEDNN_MAX_CPU_ISA', 'unset')}")
    print(f"RESULT isa torch {cap}")
    with open(a.config, "rb") as f:
        cfg = tomllib.load(f)
    if a.parts:
        parts(cfg, a.rounds)
        return
    if a.dense:
        dense(cfg, a.rounds)
        return
    for sdpa in (False, True):
        (total, fwd, bwd, opt), n = bench(cfg, sdpa, a.rounds, device)
        mode = "torch-sdpa" if sdpa else "torch-manual"
        print(
            f"RESULT {cfg['name']} {mode} {total * 1e3:.1f} forward {fwd * 1e3:.1f} backward {bwd * 1e3:.1f} "
            f"optimizer {opt * 1e3:.1f} parameters {n} (torch {torch.__version__}, {torch.get_num_threads()} threads, {device})"
        )


if __name__ == "__main__":
    main()
