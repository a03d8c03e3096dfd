"""The ICRL policy in PyTorch: the model, its initialisation, and its export
to the project's ONNX contract (docs/onnx-contract.md).

The same architecture as trainer/src/model.rs and trainer/src/encoder.rs,
built from the resolved config that `icrl-train --config PRESET
--print-config` prints: a GPT-2 style pre-LayerNorm decoder (learned
positions, causal attention, erf GELU MLP, linear step projection and action
head) and the ResNet goal-image encoder without normalisation (coordinate
channels, flattened final map). bench/torch_step.py times one training step
of it against the candle trainer; examples/pytorch/train.py trains it.

`ContractGraph` is what is exported: the encoder and the cached decoder of
the contract, written with only the operators the runtime accepts (no
LayerNormalization, Gemm, Split or ConstantOfShape), so that a file from
`torch.onnx.export` passes the graph check of `icrl-run` unchanged.
"""

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

OBS_DIM, ACTION_DIM = 7, 3


class Attention(nn.Module):
    def __init__(self, c, n_head, sdpa):
        super().__init__()
        self.c_attn, self.c_proj = nn.Linear(c, 3 * c), nn.Linear(c, c)
        self.n_head, self.sdpa = n_head, sdpa

    def forward(self, x):
        b, t, c = x.shape
        q, k, v = self.c_attn(x).split(c, dim=2)
        q, k, v = (z.view(b, t, self.n_head, c // self.n_head).transpose(1, 2) for z in (q, k, v))
        if self.sdpa:
            y = F.scaled_dot_product_attention(q, k, v, is_causal=True)
        else:
            att = (q @ k.transpose(-2, -1)) / math.sqrt(k.size(-1))
            mask = torch.ones(t, t, dtype=torch.bool).tril()
            att = att.masked_fill(~mask, float("-inf")).softmax(dim=-1)
            y = att @ v
        return self.c_proj(y.transpose(1, 2).reshape(b, t, c))


class Block(nn.Module):
    def __init__(self, c, n_head, sdpa):
        super().__init__()
        self.ln_1, self.ln_2 = nn.LayerNorm(c), nn.LayerNorm(c)
        self.attn = Attention(c, n_head, sdpa)
        self.mlp = nn.Sequential(nn.Linear(c, 4 * c), nn.GELU(), nn.Linear(4 * c, c))

    def forward(self, x):
        x = x + self.attn(self.ln_1(x))
        return x + self.mlp(self.ln_2(x))


class ResBlock(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.conv1, self.conv2 = nn.Conv2d(c, c, 3, padding=1), nn.Conv2d(c, c, 3, padding=1)

    def forward(self, x):
        return F.relu(x + self.conv2(F.relu(self.conv1(x))))


class Encoder(nn.Module):
    def __init__(self, e, s, c_out):
        super().__init__()
        cin = 3 if e["coord_channels"] else 1
        self.stem = nn.Conv2d(cin, e["stem_channels"], 3, padding=1)
        layers, c, side = [], e["stem_channels"], s
        for co, nb in zip(e["stage_channels"], e["blocks_per_stage"]):
            layers += [nn.Conv2d(c, co, 3, stride=2, padding=1), nn.ReLU()] + [ResBlock(co) for _ in range(nb)]
            c, side = co, (side + 1) // 2
        self.stages = nn.Sequential(*layers)
        self.proj = nn.Linear(c * side * side, c_out)
        g = (torch.arange(s, dtype=torch.float32) + 0.5) / s
        self.register_buffer("coords", torch.stack([g.view(1, s).expand(s, s), g.view(s, 1).expand(s, s)]) if cin == 3 else None)

    def forward(self, img):
        if self.coords is not None:
            img = torch.cat([img, self.coords.expand(img.shape[0], -1, -1, -1)], 1)
        return self.proj(self.stages(F.relu(self.stem(img))).flatten(1))


class Icrl(nn.Module):
    def __init__(self, cfg, sdpa):
        super().__init__()
        m, c = cfg["model"], cfg["model"]["n_embd"]
        self.wte, self.wpe = nn.Linear(OBS_DIM, c), nn.Parameter(torch.randn(m["block_size"], c) * 0.01)
        self.h = nn.ModuleList(Block(c, m["n_head"], sdpa) for _ in range(m["n_layer"]))
        self.ln_f, self.head = nn.LayerNorm(c), nn.Linear(c, ACTION_DIM)
        self.enc = Encoder(cfg["encoder"], cfg["data"]["env"]["image_size"], c)

    def forward(self, images, steps):
        """Actions predicted at every step token: `images (B, K, S, S)`,
        `steps (B, K, H + 1, 7)` (o_1..o_H and END) -> `(B, K, H, 3)`."""
        b, k, s, _ = images.shape
        h1, c = steps.shape[2], self.wpe.shape[1]
        img = self.enc(images.reshape(b * k, 1, s, s)).reshape(b, k, 1, c)
        x = torch.cat([img, self.wte(steps)], 2).reshape(b, k * (h1 + 1), c)
        x = x + self.wpe[: x.shape[1]]
        for blk in self.h:
            x = blk(x)
        out = self.head(self.ln_f(x)).reshape(b, k, h1 + 1, ACTION_DIM)
        return out[:, :, 1:h1]


def init_like_candle(model, n_layer):
    """The candle trainer's initialisation (trainer/src/model.rs, encoder.rs):
    linear weights N(0, 0.02), the residual projections N(0, 0.02 / sqrt(2 L)),
    positions N(0, 0.01), the encoder's projection N(0, 1 / fan_in),
    convolutions Kaiming-normal (fan in, ReLU) with each residual block's
    second one zero, every bias zero and LayerNorm the identity."""
    proj_std = 0.02 / math.sqrt(2 * n_layer)
    for name, mod in model.named_modules():
        if isinstance(mod, nn.Linear):
            if name == "enc.proj":
                std = 1.0 / math.sqrt(mod.in_features)
            elif name.endswith("attn.c_proj") or name.endswith("mlp.2"):
                std = proj_std
            else:
                std = 0.02
            nn.init.normal_(mod.weight, 0.0, std)
            nn.init.zeros_(mod.bias)
        elif isinstance(mod, nn.Conv2d):
            if name.endswith("conv2"):
                nn.init.zeros_(mod.weight)
            else:
                nn.init.kaiming_normal_(mod.weight, mode="fan_in", nonlinearity="relu")
            nn.init.zeros_(mod.bias)
        elif isinstance(mod, nn.LayerNorm):
            nn.init.ones_(mod.weight)
            nn.init.zeros_(mod.bias)
    with torch.no_grad():
        model.wpe.normal_(0.0, 0.01)


def adamw(model, optim):
    """AdamW as the candle trainer's: decay on the weights of two or more
    dimensions (not the position table), betas and epsilon from the config."""
    decay, rest = [], []
    for name, p in model.named_parameters():
        (decay if name.endswith(".weight") and p.dim() >= 2 else rest).append(p)
    groups = [{"params": decay, "weight_decay": optim["weight_decay"]}, {"params": rest, "weight_decay": 0.0}]
    return torch.optim.AdamW(groups, lr=optim["lr"], betas=(optim["beta1"], optim["beta2"]), eps=optim["eps"])


def lr_at(optim, step, total):
    """Linear warmup, then cosine from `lr` to `min_lr` at `total` steps
    (trainer/src/optim.rs, `lr_at`)."""
    if step < optim["warmup_steps"]:
        return optim["lr"] * (step + 1) / optim["warmup_steps"]
    span = max(total - optim["warmup_steps"], 1)
    progress = min((step - optim["warmup_steps"]) / span, 1.0)
    return optim["min_lr"] + 0.5 * (optim["lr"] - optim["min_lr"]) * (1.0 + math.cos(math.pi * progress))


def masked_mse(pred, targets, mask):
    """The trainer's objective: squared error of the actions where `mask` is 1."""
    return (((pred - targets) ** 2) * mask.unsqueeze(-1)).sum() / (mask.sum() * ACTION_DIM)


def _linear(x, lin):
    # MatMul + Add: nn.Linear on a 2-D input exports as Gemm, not in the contract.
    return x @ lin.weight.t() + lin.bias


def _layer_norm(x, ln):
    # ReduceMean, Sub, Mul, Sqrt, Div: opset 17 would export LayerNormalization.
    mean = x.mean(-1, keepdim=True)
    d = x - mean
    var = (d * d).mean(-1, keepdim=True)
    return d / torch.sqrt(var + ln.eps) * ln.weight + ln.bias


def _gelu(x):
    return 0.5 * x * (1.0 + torch.erf(x / math.sqrt(2.0)))


class ContractGraph(nn.Module):
    """The exported graph of docs/onnx-contract.md: `image -> image_embedding`
    and the cached decoder `token_features, token_is_image,
    token_image_embedding, past_key_values.* -> actions, present.*`."""

    def __init__(self, model):
        super().__init__()
        self.m = model

    def encode(self, image):
        enc = self.m.enc
        if enc.coords is not None:
            # Broadcast by arithmetic: the exporter writes a dynamic expand as
            # ConstantOfShape, Equal and Where, outside the contract. The
            # runtime admits only finite images in [0, 1], so `0 * image` is 0.
            image = torch.cat([image, image * 0.0 + enc.coords.unsqueeze(0)], 1)
        x = F.relu(enc.stem(image))
        x = enc.stages(x).flatten(1)
        return _linear(x, enc.proj)

    def forward(self, image, token_features, token_is_image, token_image_embedding, *past):
        m = self.m
        emb = self.encode(image)
        x = token_is_image * token_image_embedding + (1.0 - token_is_image) * _linear(token_features, m.wte)
        b, t, c = x.shape
        p = past[0].shape[2]
        x = x + m.wpe[torch.arange(t) + p]
        # Query p + i attends to keys 0 .. p + i.
        masked = torch.arange(p + t).unsqueeze(0) > (torch.arange(t) + p).unsqueeze(1)
        presents = []
        for i, blk in enumerate(m.h):
            a = blk.attn
            hd = c // a.n_head
            qkv = _linear(_layer_norm(x, blk.ln_1), a.c_attn)
            q, k, v = (qkv[:, :, j * c:(j + 1) * c].reshape(b, t, a.n_head, hd).transpose(1, 2) for j in range(3))
            k = torch.cat([past[2 * i], k], 2)
            v = torch.cat([past[2 * i + 1], v], 2)
            presents += [k, v]
            att = (q @ k.transpose(-2, -1)) / math.sqrt(hd)
            att = torch.where(masked, torch.tensor(float("-inf")), att).softmax(-1)
            y = (att @ v).transpose(1, 2).reshape(b, t, c)
            x = x + _linear(y, a.c_proj)
            hid = _gelu(_linear(_layer_norm(x, blk.ln_2), blk.mlp[0]))
            x = x + _linear(hid, blk.mlp[2])
        actions = _linear(_layer_norm(x, m.ln_f), m.head)
        return (emb, actions, *presents)


def io_names(n_layer):
    """The contract's input and output names, in the graph's order."""
    past = [f"past_key_values.{i}.{kv}" for i in range(n_layer) for kv in ("key", "value")]
    present = [f"present.{i}.{kv}" for i in range(n_layer) for kv in ("key", "value")]
    inputs = ["image", "token_features", "token_is_image", "token_image_embedding", *past]
    return inputs, ["image_embedding", "actions", *present]


def export_onnx(model, cfg, path, metadata):
    """Writes `model` to `path` under the contract (opset 17, IR version 8)
    with `metadata` as its `metadata_props`. Needs the `onnx` package."""
    import onnx

    m = cfg["model"]
    n_layer, c, n_head = m["n_layer"], m["n_embd"], m["n_head"]
    s = cfg["data"]["env"]["image_size"]
    hd = c // n_head
    inputs, outputs = io_names(n_layer)
    p0, t0 = 3, 2
    dummy = (
        torch.zeros(1, 1, s, s),
        torch.zeros(1, t0, OBS_DIM),
        torch.zeros(1, t0, 1),
        torch.zeros(1, t0, c),
        *[torch.zeros(1, n_head, p0, hd) for _ in range(2 * n_layer)],
    )
    axes = {"image": {0: "N"}, "image_embedding": {0: "N"}}
    for name in ("token_features", "token_is_image", "token_image_embedding", "actions"):
        axes[name] = {0: "B", 1: "T"}
    for name in inputs[4:]:
        axes[name] = {0: "B", 2: "P"}
    for name in outputs[2:]:
        axes[name] = {0: "B", 2: "PT"}
    graph = ContractGraph(model).eval()
    with torch.no_grad():
        torch.onnx.export(
            graph, dummy, path, input_names=inputs, output_names=outputs, dynamic_axes=axes,
            opset_version=17, dynamo=False, do_constant_folding=True,
        )
    proto = onnx.load(path)
    proto.ir_version = 8
    del proto.metadata_props[:]
    for k, v in metadata.items():
        proto.metadata_props.add(key=k, value=str(v))
    onnx.save(proto, path)
