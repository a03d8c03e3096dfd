"""icrl.data: the trainer's training batches, byte for byte icrl-train's."""

import hashlib
import json
import os
import subprocess

import numpy as np
import pytest

import icrl

BIN = os.environ.get("ICRL_BIN_DIR", "target/debug")


def digests(batch):
    return {k: hashlib.sha256(np.ascontiguousarray(v, dtype="<f4").tobytes()).hexdigest() for k, v in batch.items()}


def rust_digests(config, batches, seed):
    args = [os.path.join(BIN, "icrl-train"), "--config", str(config), "--seed", str(seed), "--data-digest", str(batches)]
    return json.loads(subprocess.run(args, check=True, capture_output=True, text=True).stdout)


@pytest.mark.parametrize("table", ["batch_size = 4\n", "batch_size = 4\nn = 16\n[data.sequence]\npairing = \"transfer\"\nepisodes = 3\ninput_noise_max = 0.1\n"])
def test_the_stream_is_icrl_trains_byte_for_byte(tmp_path, table):
    config = tmp_path / "run.toml"
    config.write_text("[model]\nblock_size = 156\n[data]\n" + table)
    rust = rust_digests(config, 2, seed=3)
    for stream in (icrl.data.sequences(config, seed=3), icrl.data.sequences(icrl.data._section(config), seed=3)):
        assert [digests(next(stream)) for _ in range(2)] == rust
    assert [digests(next(icrl.data.sequences(config, seed=4)))] != rust[:1], "the seed is the run's"


def test_batches_have_the_documented_shapes_and_the_played_contexts_are_refused():
    stream = icrl.data.sequences({"batch_size": 2}, seed=0)
    b = next(stream)
    k, h = stream.episodes, stream.horizon
    assert b["images"].shape == (2, k, 32, 32) and b["steps"].shape == (2, k, h + 1, 7)
    assert b["targets"].shape == (2, k, h, 3) and b["mask"].shape == (2, k, h) and b["dynamics"].shape == (2, k, 6)
    assert all(v.dtype == np.float32 for v in b.values())
    assert not np.array_equal(next(stream)["images"], b["images"]), "the stream moves on"
    assert stream.section["sequence"]["input_noise_max"] == 0.1, "the trainer's defaults"
    with pytest.raises(ValueError, match="played by the model being trained"):
        icrl.data.sequences({"sequence": {"context": "attempts", "episodes": 4}})
    with pytest.raises(ValueError, match="unknown field `batch`"):
        icrl.data.sequences({"batch": 4})
