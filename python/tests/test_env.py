import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import icrl
from conftest import cli_json


def test_the_registered_env_passes_gymnasiums_checker():
    env = gymnasium.make("icrl/Strokes-v0")
    check_env(env.unwrapped)
    obs, info = env.reset(seed=3)
    assert obs["goal_image"].shape == (32, 32) and obs["goal_image"].dtype == np.float32
    assert obs["step_token"].shape == (7,) and not obs["step_token"].any()
    assert env.observation_space.contains(obs)
    assert "dynamics" not in info, "the hidden dynamics stay hidden unless asked for"


def test_normalized_actions_pass_gymnasiums_checker_without_a_warning():
    import warnings

    env = gymnasium.make("icrl/Strokes-v0", normalize_actions=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []
    space = env.unwrapped.observation_space["step_token"]
    assert np.isfinite(space.low).all() and np.isfinite(space.high).all()
    assert env.action_space.low.tolist() == [-1, -1, -1] and env.action_space.high.tolist() == [1, 1, 1]


@pytest.mark.parametrize("goal_format", ["channel", "uint8"])
def test_the_goal_image_with_a_channel_axis_or_as_uint8_passes_the_checker(goal_format):
    import warnings

    env = gymnasium.make("icrl/Strokes-v0", normalize_actions=True, goal_format=goal_format)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # No "unconventional shape" warning: an image space, channel first.
    assert [str(w.message) for w in caught] == []
    square = icrl.StrokeEnv(normalize_actions=True)
    obs, _ = env.reset(seed=5)
    ref, _ = square.reset(seed=5)
    assert obs["goal_image"].shape == (1, 32, 32) and env.observation_space.contains(obs)
    if goal_format == "uint8":
        assert obs["goal_image"].dtype == np.uint8
        assert np.abs(obs["goal_image"][0] / 255.0 - ref["goal_image"]).max() <= 0.5 / 255 + 1e-7
    else:
        assert np.array_equal(obs["goal_image"][0], ref["goal_image"])
    with pytest.raises(ValueError, match="goal_format"):
        icrl.StrokeEnv(goal_format="rgb")


def test_normalized_actions_map_onto_the_box_and_keep_the_tokens_in_bounds():
    plain = icrl.StrokeEnv(reveal_dynamics=True)
    norm = icrl.StrokeEnv(reveal_dynamics=True, normalize_actions=True)
    plain.reset(seed=5)
    obs, _ = norm.reset(seed=5)
    rng = np.random.default_rng(0)
    for t in range(norm.horizon):
        # Beyond [-1, 1] too: clipped, so the executed action stays in the box.
        a = rng.uniform(-1.5, 1.5, 3).astype(np.float32)
        inner = norm.unwrapped.unnormalize(a)
        o1, r1, *_ = plain.step(inner)
        o2, r2, *_ = norm.step(a)
        np.testing.assert_array_equal(o1["step_token"], o2["step_token"])
        assert r1 == r2
        assert norm.observation_space.contains(o2), (t, o2["step_token"])
    assert norm.unwrapped.unnormalize([-1, -1, -1]).tolist() == [-1, -1, 0]
    assert norm.unwrapped.unnormalize([1, 1, 1]).tolist() == [2, 2, 1]
    assert norm.unwrapped.unnormalize([0, 0, 0])[2] == 0.5, "lift >= 0 lifts the pen"


def test_the_same_seed_gives_the_episodes_of_the_rust_cli():
    # icrl-env episodes runs the same TaskEnv with the expert's actions.
    rust = cli_json("icrl-env", "episodes", "--split", "test", "--seed", "11", "--episodes", "3", "--next", "fresh")
    env = icrl.StrokeEnv(split="test", reveal_dynamics=True)
    for k, want in enumerate(rust):
        obs, info = env.reset(seed=11 if k == 0 else None)
        assert info["task"] == want["task"]
        np.testing.assert_array_equal(obs["goal_image"].reshape(-1), np.asarray(want["goal_image"], np.float32))
        assert info["dynamics"]["rotation"] == np.float32(want["dynamics"]["rotation"])
        actions = env.expert_actions()
        np.testing.assert_array_equal(actions, np.asarray(want["actions"], np.float32))
        for t, a in enumerate(actions):
            obs, reward, terminated, truncated, info = env.step(a)
            np.testing.assert_allclose(obs["step_token"], want["observations"][t], atol=1e-6, rtol=0)
            assert abs(reward - want["rewards"][t]) <= 1e-6
            np.testing.assert_array_equal(info["expert_action"], a)
            assert terminated == (t == env.horizon - 1) and not truncated


def test_reset_options_pick_the_next_task_and_bad_ones_are_refused():
    env = icrl.StrokeEnv(reveal_dynamics=True)
    _, first = env.reset(seed=5)
    _, same = env.reset(options={"task": "same"})
    assert same["task"] == first["task"]
    _, transfer = env.reset(options={"task": "transfer"})
    assert transfer["task"] != first["task"]
    assert transfer["dynamics"]["zoom"] == first["dynamics"]["zoom"]
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"colour": "red"})
    with pytest.raises(ValueError, match="task"):
        env.reset(options={"task": "sideways"})
    with pytest.raises(ValueError, match="previous episode"):
        icrl.StrokeEnv().reset(seed=1, options={"task": "same"})


def test_bad_settings_actions_and_misuse_raise_value_errors_with_the_rust_message():
    with pytest.raises(ValueError, match="image_size"):
        icrl.StrokeEnv(image_size=0)
    with pytest.raises(ValueError, match="source"):
        icrl.StrokeEnv(source="mnist")
    with pytest.raises(ValueError, match="split"):
        icrl.StrokeEnv(split="validation")
    env = icrl.StrokeEnv()
    with pytest.raises(ValueError):
        env.step([0.5, 0.5, 0.0])  # before reset
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step([np.nan, 0.5, 0.0])
    with pytest.raises(ValueError, match="3 numbers"):
        env.step([0.5, 0.5])
    for _ in range(env.horizon):
        env.step([0.5, 0.5, 0.0])
    with pytest.raises(ValueError, match="finished episode"):
        env.step([0.5, 0.5, 0.0])
    with pytest.raises(ValueError, match="reveal_dynamics"):
        env.expert_actions()


def test_rgb_array_rendering_shows_the_written_strokes():
    env = icrl.StrokeEnv(render_mode="rgb_array", render_side=128, augment=False, reveal_dynamics=True)
    env.reset(seed=2)
    before = env.render()
    assert before.shape == (128, 128, 3) and before.dtype == np.uint8
    for a in env.expert_actions():
        env.step(a)
    after = env.render()
    colourful = lambda img: int((np.ptp(img.astype(int), axis=2) > 60).sum())
    assert colourful(after) > colourful(before) + 100, "the expert's strokes are drawn in colour over the goal"


def test_omniglot_source_reads_omniglot_dir(capsys):
    import os

    if not os.environ.get("OMNIGLOT_DIR"):
        # CI provides the data: a skip there would hide a broken install step.
        assert os.environ.get("CI", "") in ("", "0", "false"), "OMNIGLOT_DIR is unset under CI"
        with capsys.disabled():
            print("\nOMNIGLOT_DIR is not set: skipping the Omniglot environment test")
        pytest.skip("OMNIGLOT_DIR is not set")
    env = icrl.StrokeEnv(source="omniglot", split="test")
    obs, info = env.reset(seed=0)
    assert "Korean" in info["task"] or "Tagalog" in info["task"], info["task"]
    with pytest.raises(FileNotFoundError, match="nowhere"):
        icrl.StrokeEnv(source="omniglot", data="/nowhere/omniglot")
