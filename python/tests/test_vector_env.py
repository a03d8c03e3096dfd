"""The vectorised environment: N StrokeEnvs in one Rust call, step for step
the episodes of gymnasium's SyncVectorEnv over single StrokeEnvs."""

import gymnasium
import numpy as np
import pytest

import icrl


def play(env, actions, seed):
    obs, _ = env.reset(seed=seed)
    out = [(obs["goal_image"].copy(), obs["step_token"].copy(), None, None, None)]
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        out.append((obs["goal_image"].copy(), obs["step_token"].copy(), np.asarray(r, np.float32), np.asarray(term), np.asarray(trunc)))
    return out


@pytest.mark.parametrize("normalize", [False, True])
def test_the_vector_env_plays_the_episodes_of_single_envs_autoreset_included(normalize):
    n, h = 3, 50
    ours = gymnasium.make_vec("icrl/Strokes-v0", num_envs=n, normalize_actions=normalize)
    assert isinstance(ours, icrl.StrokeVectorEnv)
    theirs = gymnasium.vector.SyncVectorEnv([lambda: icrl.StrokeEnv(normalize_actions=normalize) for _ in range(n)])
    assert ours.single_observation_space == theirs.single_observation_space
    assert ours.single_action_space == theirs.single_action_space
    rng = np.random.default_rng(0)
    # Two whole episodes and the autoreset step between them, and a little more.
    actions = [rng.uniform(-1, 1, (n, 3)).astype(np.float32) for _ in range(2 * h + 5)]
    a, b = play(ours, actions, 11), play(theirs, actions, 11)
    ended = 0
    for t, (x, y) in enumerate(zip(a, b)):
        assert np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1]), f"step {t}: observations differ"
        if t:
            assert np.array_equal(x[2], y[2].astype(np.float32)), f"step {t}: rewards"
            assert np.array_equal(x[3], y[3]) and np.array_equal(x[4], y[4]), f"step {t}: flags"
            ended += int(x[3].sum())
        assert ours.observation_space.contains({"goal_image": x[0], "step_token": x[1]}), f"step {t}"
    assert ended == 2 * n, "every environment ended two episodes"


def test_the_vector_env_offers_the_goal_images_as_the_single_envs_do():
    n = 2
    ours = gymnasium.make_vec("icrl/Strokes-v0", num_envs=n, goal_format="uint8")
    theirs = gymnasium.vector.SyncVectorEnv([lambda: icrl.StrokeEnv(goal_format="uint8") for _ in range(n)])
    assert ours.single_observation_space == theirs.single_observation_space
    a, b = ours.reset(seed=4)[0], theirs.reset(seed=4)[0]
    assert a["goal_image"].shape == (n, 1, 32, 32) and a["goal_image"].dtype == np.uint8
    assert np.array_equal(a["goal_image"], b["goal_image"])


def test_the_vector_env_refuses_bad_actions_and_options():
    env = icrl.StrokeVectorEnv(num_envs=2)
    env.reset(seed=[3, 4])
    with pytest.raises(ValueError, match=r"actions are \(num_envs, 3\) = \(2, 3\)"):
        env.step(np.zeros(3, np.float32))
    with pytest.raises(ValueError, match="environment 1: invalid action .*must be finite"):
        env.step(np.array([[0.5, 0.5, 0.0], [np.nan, 0.5, 0.0]], np.float32))
    with pytest.raises(ValueError, match="3 seeds for 2 environments"):
        env.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"task": "same"})
    with pytest.raises(ValueError, match="num_envs must be at least 1"):
        icrl.StrokeVectorEnv(num_envs=0)
