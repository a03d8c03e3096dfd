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
    """The float arrays' digests, as icrl-train prints them (the task keys are not in its stream)."""
    return {k: hashlib.sha256(np.ascontiguousarray(v, dtype="<f4").tobytes()).hexdigest()
            for k, v in batch.items() if k != "task_ids"}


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
    assert all(v.dtype == np.float32 for key, v in b.items() if key != "task_ids")
    # The task keys: a sequence's episodes share their task under `same`, and
    # a pool of 4 tasks shows at most 4 keys however many batches are drawn.
    assert b["task_ids"].shape == (2, k) and b["task_ids"].dtype == np.uint64
    assert (b["task_ids"] == b["task_ids"][:, :1]).all()
    pooled = icrl.data.sequences({"batch_size": 8, "n": 4}, seed=0)
    keys = {int(x) for _ in range(5) for x in next(pooled)["task_ids"].ravel()}
    assert 1 < len(keys) <= 4, keys
    fresh = next(icrl.data.sequences({"batch_size": 8}, seed=0))["task_ids"][:, 0]
    assert len(set(fresh.tolist())) == 8, "N = all: a fresh task per sequence"
    assert not np.array_equal(next(stream)["images"], b["images"]), "the stream moves on"
    assert stream.section["sequence"]["input_noise_max"] == 0.1, "the trainer's defaults"
    with pytest.raises(ValueError, match="played by the model being trained.*pass player="):
        icrl.data.sequences({"sequence": {"context": "attempts", "episodes": 4}})
    with pytest.raises(ValueError, match="pass player="):
        icrl.data.sequences({"sequence": {"trial_policy": "model", "model_trial_share": 0.5}})
    with pytest.raises(ValueError, match="unknown field `batch`"):
        icrl.data.sequences({"batch": 4})


ATTEMPTS = {"batch_size": 3, "sequence": {"context": "attempts", "episodes": 4}}
REWARD = list(icrl._icrl.OBS_LAYOUT).index("prev_reward")


class Recorder:
    """A player that writes at a fixed point and keeps every context it saw."""

    def __init__(self, point=(0.5, 0.5)):
        self.point, self.calls = point, []

    def __call__(self, episode, step, context):
        self.calls.append((episode, step, {k: np.array(v) for k, v in context.items()}))
        n = len(context["sequences"])
        return np.tile(np.array([*self.point, 0.0], dtype=np.float32), (n, 1))


def test_the_attempts_are_the_players_and_it_reads_only_what_was_played():
    player = Recorder()
    stream = icrl.data.sequences(ATTEMPTS, seed=2, player=player)
    b = next(stream)
    k, h = stream.episodes, stream.horizon
    assert [(e, t) for e, t, _ in player.calls] == [(e, t) for e in range(k) for t in range(h)]
    # Every attempt executed the player's point: the tokens hold it, and each
    # reward is minus its distance to the step's target (the expert's point).
    assert np.allclose(b["steps"][:, :, 1:, :2], 0.5)
    gap = np.linalg.norm(b["targets"][..., :2] - 0.5, axis=-1)
    assert np.allclose(b["steps"][:, :, 1:, REWARD], -gap, atol=1e-6)
    for e, t, ctx in player.calls:
        assert ctx["sequences"].tolist() == [0, 1, 2] and np.array_equal(ctx["images"], b["images"])
        seen = ctx["steps"]
        assert np.array_equal(seen[:, :e], b["steps"][:, :e]), "earlier attempts as played"
        assert np.array_equal(seen[:, e, : t + 1], b["steps"][:, e, : t + 1]), "this attempt so far"
        assert not seen[:, e, t + 1 :].any() and not seen[:, e + 1 :].any(), "nothing to come"
    # The same player and seed, the same batch; another point, other tokens.
    again = next(icrl.data.sequences(ATTEMPTS, seed=2, player=Recorder()))
    assert all(np.array_equal(again[key], b[key]) for key in b)
    other = next(icrl.data.sequences(ATTEMPTS, seed=2, player=Recorder((0.3, 0.6))))
    assert np.array_equal(other["images"], b["images"]) and not np.array_equal(other["steps"], b["steps"])


def test_the_teachers_probes_and_the_on_policy_trials_ask_only_for_the_players_episodes():
    probed = dict(ATTEMPTS, sequence=dict(ATTEMPTS["sequence"], attempt_teacher="trilateration", attempt_noise_max=0.3))
    player = Recorder()
    b = next(icrl.data.sequences(probed, seed=1, player=player))
    assert sorted({e for e, _, _ in player.calls}) == [0, 3], "attempts 2 and 3 are the teacher's"
    assert not np.allclose(b["steps"][:, 1:3, 1:, :2], 0.5), "the teacher executed its probes"
    on_policy = {"batch_size": 4, "sequence": {"trial_policy": "model", "model_trial_share": 0.5}}
    player = Recorder()
    b = next(icrl.data.sequences(on_policy, seed=1, player=player))
    assert {(e, tuple(ctx["sequences"].tolist())) for e, _, ctx in player.calls} == {(1, (0, 1))}
    assert np.allclose(b["steps"][:2, 1, 1:, :2], 0.5) and not np.allclose(b["steps"][2:, 1, 1:, :2], 0.5)
    plain = next(icrl.data.sequences(dict(on_policy, sequence={"trial_policy": "model", "model_trial_share": 0.0})))
    assert plain["steps"].shape == b["steps"].shape, "a share of 0 needs no player"


def test_a_bad_player_is_named():
    def nan(e, t, ctx):
        return np.full((len(ctx["sequences"]), 3), np.nan)

    with pytest.raises(ValueError, match="non-finite value NaN for sequence 0"):
        next(icrl.data.sequences(ATTEMPTS, player=nan))
    with pytest.raises(ValueError, match=r"shape \(2,\), not \(3, 3\)"):
        next(icrl.data.sequences(ATTEMPTS, player=lambda e, t, ctx: [0.5, 0.5]))

    def broken(e, t, ctx):
        raise KeyError("the user's own error")

    with pytest.raises(KeyError, match="the user's own error"):
        next(icrl.data.sequences(ATTEMPTS, player=broken))
    with pytest.raises(ValueError, match="must be callable"):
        icrl.data.sequences(ATTEMPTS, player=3)
