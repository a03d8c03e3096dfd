"""icrl.evaluate on a policy from outside the project (the policy protocol):
the same report as the native path, and failures named by task, episode and
step."""

import numpy as np
import pytest

import icrl


class Wrapped:
    """A user's policy: a plain class with the protocol's methods, here
    calling the shipped model inside (as a PyTorch model would its forward)."""

    name = "wrapped"

    def __init__(self, shipped="default"):
        self.inner = icrl.Policy(shipped=shipped)
        self.calls = {"reset": 0, "act": 0, "end_episode": 0, "begin_episode": 0}

    def reset(self, goal_image, demonstration):
        self.calls["reset"] += 1
        assert goal_image.shape == (self.inner.image_size,) * 2 and goal_image.dtype == np.float32
        if demonstration is not None:
            for d in demonstration:
                assert d["actions"].shape == (self.inner.horizon, 3) and d["pens"].shape == (self.inner.horizon, 2)
        self.inner.reset(goal_image, demonstration)

    def act(self, obs):
        self.calls["act"] += 1
        return self.inner.act(obs)

    def end_episode(self, obs):
        self.calls["end_episode"] += 1
        self.inner.end_episode(obs)

    def begin_episode(self, goal_image):
        self.calls["begin_episode"] += 1
        self.inner.begin_episode(goal_image)


def same_but_the_name(ours, native, name="wrapped"):
    """The protocol's report is the native one to the last digit, the model's
    label (in its rows, curves and ablations) excepted."""
    native_name = native["rows"][0]["policy"]
    assert ours["rows"][0]["policy"] == name

    def relabel(v):
        if isinstance(v, str):
            return native_name + v[len(name):] if v.startswith(name) else v
        if isinstance(v, list):
            return [relabel(x) for x in v]
        if isinstance(v, dict):
            return {k: relabel(x) for k, x in v.items()}
        return v

    assert relabel(ours) == native


def test_a_wrapped_model_scores_as_the_native_model_to_the_last_digit():
    options = dict(tasks=6, seed=3, constant_reward=True, blank_goal="trial", order_free=True, demo_noise=[0.2])
    wrapped = Wrapped()
    ours = icrl.evaluate(wrapped, **options)
    native = icrl.evaluate(icrl.Policy(), **options)
    assert wrapped.calls["act"] > 0 and wrapped.calls["reset"] > 0
    same_but_the_name(ours, native)


def test_the_attempts_evaluation_goes_through_the_protocol():
    attempts = icrl.Policy(shipped="attempts")
    options = dict(tasks=3, seed=2, attempts=4, ablate_rewards=True)
    wrapped = Wrapped("attempts")
    ours = icrl.evaluate(wrapped, like=attempts, **options)
    native = icrl.evaluate(attempts, **options)
    assert wrapped.calls["begin_episode"] > 0
    same_but_the_name(ours, native)


class Scripted:
    """A policy that writes the canvas's centre, and misbehaves at one step
    of one task's first written episode."""

    def __init__(self, bad_task, bad_step, bad):
        self.task, self.t = -1, 0
        self.bad_task, self.bad_step, self.bad = bad_task, bad_step, bad

    def reset(self, goal_image, demonstration):
        self.task += 1
        self.t = 0

    def begin_episode(self, goal_image):
        self.t = 0

    def act(self, obs):
        self.t += 1
        # Each task is played zero-shot, then after its demonstration: two resets.
        if self.task // 2 == self.bad_task and self.t == self.bad_step:
            return self.bad()
        return np.array([0.5, 0.5, 0.0], dtype=np.float32)

    def end_episode(self, obs):
        pass


def test_a_policy_that_raises_is_named_by_task_episode_and_step_with_its_exception_chained():
    def boom():
        raise KeyError("no such head")

    with pytest.raises(RuntimeError, match=r"task 1 \(seed 4\): episode 1: step 5: Scripted.act raised KeyError") as e:
        icrl.evaluate(Scripted(1, 5, boom), tasks=3, seed=3)
    assert isinstance(e.value.__cause__.__cause__, KeyError)


def test_a_non_finite_or_misshapen_action_is_refused_with_the_step_named():
    with pytest.raises(ValueError, match=r"task 0 \(seed 3\): episode 1: step 2: Scripted.act returned a non-finite action"):
        icrl.evaluate(Scripted(0, 2, lambda: [0.5, float("nan"), 0.0]), tasks=2, seed=3)
    with pytest.raises(ValueError, match=r"step 3: Scripted.act returned shape \(2,\)"):
        icrl.evaluate(Scripted(0, 3, lambda: np.zeros(2)), tasks=2, seed=3)
    with pytest.raises(ValueError, match=r"returned 'left', not an action"):
        icrl.evaluate(Scripted(0, 1, lambda: "left"), tasks=2, seed=3)


def test_a_scripted_policy_gets_a_full_report_beside_the_references():
    r = icrl.evaluate(Scripted(-1, 0, None), tasks=3, seed=3)
    names = [row["policy"] for row in r["rows"]]
    assert names[0] == "Scripted" and "expert" in names and "mean" in names
    assert r["rows"][0]["one_shot"]["mean"] > r["rows"][names.index("expert")]["one_shot"]["mean"]


def test_what_is_not_a_policy_is_refused_by_name():
    class Half:
        def reset(self, goal_image, demonstration):
            pass

        def act(self, obs):
            return [0.5, 0.5, 0.0]

    with pytest.raises(ValueError, match=r"Half lacks \['end_episode', 'begin_episode'\]"):
        icrl.evaluate(Half(), tasks=2)
    with pytest.raises(ValueError, match="like takes an icrl.Policy"):
        icrl.evaluate(Scripted(-1, 0, None), tasks=2, like="models/tiny-synthetic")
    with pytest.raises(ValueError, match="scored on its own training settings"):
        icrl.evaluate(icrl.Policy(), tasks=2, like=icrl.Policy())
