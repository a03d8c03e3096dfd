"""An exported ICRL policy run by the tract runtime."""

import json
import os
import warnings
from typing import Any, Dict, Iterable, Mapping, Optional, Sequence, Union

import numpy as np

from . import _icrl, protocol

DemoLike = Union[str, "os.PathLike[str]", Mapping[str, Any]]


def _demo_text(demo: DemoLike):
    """A demo file's text and a name for errors, from a path or a dict."""
    if isinstance(demo, Mapping):
        return json.dumps(dict(demo)), "<demo dict>"
    path = os.fspath(demo)
    with open(path, encoding="utf-8") as f:
        return f.read(), path


def _token(obs) -> list:
    """The 7-float step token from an observation dict of StrokeEnv or an array."""
    if isinstance(obs, Mapping):
        if "step_token" not in obs:
            raise ValueError("an observation dict needs the key 'step_token' (as StrokeEnv returns)")
        obs = obs["step_token"]
    a = np.asarray(obs, dtype=np.float32).reshape(-1)
    if a.shape != (len(_icrl.OBS_LAYOUT),):
        raise ValueError(f"a step token has {len(_icrl.OBS_LAYOUT)} features {tuple(_icrl.OBS_LAYOUT)}, got shape {np.shape(obs)}")
    return [float(v) for v in a]


def _pixels(image) -> list:
    return [float(v) for v in np.asarray(image, dtype=np.float32).reshape(-1)]


class UnsealedModelWarning(UserWarning):
    """A model file was loaded without an integrity seal: damage to it cannot be detected."""


class Policy:
    """An exported ICRL model (``model.onnx`` written by ``icrl-train``).

    ``Policy()`` loads the shipped default model (models/tiny-synthetic),
    ``Policy(shipped="attempts")`` the shipped model that learns from its own
    attempts and rewards with no demonstration (models/tiny-attempts-synthetic).
    A file without the integrity seal (an export from before sealing) loads
    with an :class:`UnsealedModelWarning`; ``require_seal=True`` (or the
    environment variable ``ICRL_REQUIRE_SEAL=1``) refuses it with a
    ``ValueError``. A damaged sealed file is always refused.

    Whole rollouts: ``policy.rollout(demo)`` on a demo file or dict (see
    :func:`icrl.make_demo`). Step by step, in your own loop::

        env = icrl.StrokeEnv()
        obs, info = env.reset(seed=0)
        policy.reset(obs["goal_image"], demonstration)   # or None: zero-shot
        while True:
            obs, reward, terminated, truncated, info = env.step(policy.act(obs))
            if terminated:
                break

    where ``demonstration`` is a demo file's ``demonstration`` section (a dict
    with ``goal_image``, ``actions``, ``pens``, ``rewards``) or a list of them.
    The context lives in the policy: one policy object runs one rollout at a
    time, from one thread.
    """

    def __init__(self, path: Optional[Union[str, "os.PathLike[str]"]] = None, require_seal: bool = False, shipped: str = "default"):
        self._core = _icrl.PolicyCore(None if path is None else os.fspath(path), bool(require_seal), str(shipped))
        self.info: Dict[str, Any] = json.loads(self._core.info_json())
        if self.info.get("digest") is None:
            # An unsealed file (an export from before sealing) loads unless the
            # seal is required; the user hears of it, as on the command line.
            shown = os.fspath(path)
            warnings.warn(f"{shown} carries no integrity seal (exported before sealing), so damage to it cannot be detected; `icrl-run seal {shown}` adds one, and require_seal=True or ICRL_REQUIRE_SEAL=1 refuses such files", UnsealedModelWarning, stacklevel=2)

    @property
    def horizon(self) -> int:
        """Steps per episode H."""
        return int(self.info["horizon"])

    @property
    def image_size(self) -> int:
        """Goal-image side S."""
        return int(self.info["image_size"])

    def rollout(self, demo: DemoLike) -> Dict[str, Any]:
        """One-shot ICRL on a demo: the policy reads the demonstration, then
        writes the query closed loop. Returns what ``icrl-run --demo`` prints:
        ``actions`` (H, 3), ``pens`` (H, 2), ``rewards`` (H,) and ``distance``
        when the query's target is known (else None), ``demo_distance``,
        ``context_tokens``."""
        text, name = _demo_text(demo)
        out = json.loads(self._core.rollout_json(text, name))
        for key in ("actions", "pens", "rewards"):
            if out.get(key) is not None:
                out[key] = np.asarray(out[key], dtype=np.float32)
        return out

    def attempts(self, demo: DemoLike, attempts: int = 4) -> list:
        """Learning from its own rewards on a demo's query, with no
        demonstration: ``attempts`` attempts in one context, each after the
        ones before it and their rewards. Returns one dict per attempt, as
        :meth:`rollout` does (``actions``, ``pens``, ``rewards``, ``distance``).
        The query's drawing must be known (its rewards are the teacher) and
        the model's context must hold the attempts (4 for the shipped
        attempts model)."""
        text, name = _demo_text(demo)
        out = json.loads(self._core.attempts_json(text, name, int(attempts)))
        for a in out:
            for key in ("actions", "pens", "rewards"):
                a[key] = np.asarray(a[key], dtype=np.float32)
        return out

    def reset(self, goal_image, demonstration: Union[None, Mapping[str, Any], Iterable[Mapping[str, Any]]] = None) -> None:
        """Starts a new context: reads the demonstrated episode(s), then begins
        the episode whose goal image is ``goal_image`` (S x S)."""
        self._core.reset()
        if demonstration is not None:
            demos = [demonstration] if isinstance(demonstration, Mapping) else list(demonstration)
            for d in demos:
                missing = [k for k in ("goal_image", "actions", "pens", "rewards") if k not in d]
                if missing:
                    raise ValueError(f"a demonstration needs goal_image, actions, pens and rewards; missing {missing}")
                self._core.observe_demonstration(
                    _pixels(d["goal_image"]),
                    [[float(v) for v in a] for a in np.asarray(d["actions"], dtype=np.float32).reshape(-1, 3)],
                    [[float(v) for v in p] for p in np.asarray(d["pens"], dtype=np.float32).reshape(-1, 2)],
                    [float(r) for r in np.asarray(d["rewards"], dtype=np.float32).reshape(-1)],
                )
        self._core.begin_episode(_pixels(goal_image))

    def act(self, obs) -> np.ndarray:
        """The next action ``(x, y, lift)`` as float32, given the observation
        (StrokeEnv's dict, or the 7-float step token)."""
        return np.asarray(self._core.act(_token(obs)), dtype=np.float32)

    def end_episode(self, obs) -> None:
        """Feeds the END token (the observation after the last step), so that
        another episode can follow in the same context with :meth:`begin_episode`."""
        self._core.end_episode(_token(obs))

    def begin_episode(self, goal_image) -> None:
        """Starts another episode in the same context."""
        self._core.begin_episode(_pixels(goal_image))

    @property
    def context_tokens(self) -> int:
        """Tokens in the context so far."""
        return self._core.context_len()


def evaluate(policy: Any, tasks: int = 200, split: str = "test", seed: int = 1, source: Optional[str] = None, n: Optional[Union[str, int]] = None, pairing: Optional[str] = None, constant_reward: bool = False, blank_goal: Optional[str] = None, standard_augment: bool = False, oracles: bool = False, attempts: int = 0, order_free: bool = False, ablate_rewards: bool = False, demo_noise: Sequence[float] = (), like: Optional[Policy] = None) -> Dict[str, Any]:
    """Closed-loop evaluation of ``policy`` with the reference policies on the
    same tasks: the dict ``icrl-run eval --json`` prints (``rows`` with each
    policy's zero- and one-shot distances, intervals and success rates).
    Unset settings default to those the model was trained with.

    ``policy`` is an :class:`icrl.Policy` or any object that follows the
    policy protocol (:mod:`icrl.protocol`: ``reset``, ``act``,
    ``end_episode``, ``begin_episode``, numpy in and out), such as a model
    trained in PyTorch or JAX. Such a policy is scored on the tasks that the
    training settings of ``like`` draw (default: the shipped default model,
    whose settings the committed tables use), with the same seeds, pairings,
    references and report as ``icrl-run eval --json``; every option below
    applies to it too. A failure of the policy (an exception, a non-finite
    action, an action of the wrong shape) is raised with the task, episode
    and step named, the original exception chained.
    ``constant_reward`` adds a row with every fed-back reward replaced by the
    expert's; ``blank_goal`` (``"trial"`` or ``"all"``) adds a row with the
    goal images of the written episodes (or of every episode) blanked;
    ``standard_augment`` draws held-out tasks with the standard augmentations
    instead of the model's trained ones (``augment`` in the result says which);
    ``oracles`` adds the drawing-order oracles' rows (``order-blind``,
    ``order-mean``, ``order-demo``, ``order-search``, ``order-canonical``: told each trial's dynamics and ink, not its order).
    ``attempts`` (N > 0) also plays N attempts at each task with no
    demonstration, each after the model's own earlier attempts and rewards:
    ``attempts`` in the result lists one curve per policy (the model's first,
    then ``reward-trilateration``, ``reward-image``, ``reward-continuity``, ``reward-ink``, ``mean``
    and, with N >= 2, ``<model> then reward-continuity``: the floor after the model's own
    attempt 1), each with the
    distance of attempt 1..N. ``order_free`` also scores each one-shot trial
    against its ink in the best stroke order and directions (``order_free``
    in the result: ``[policy, interval]`` pairs, the model first).
    ``ablate_rewards`` (with ``attempts``) also plays the model's curve with
    every reward replaced by the mean reward of its own curve
    (``attempts_rewards_replaced``). ``demo_noise`` (deviations, e.g.
    ``[0.05, 0.1, 0.2, 0.3]``) prompts the model with suboptimal
    demonstrations, the expert's actions with that much noise executed and
    their rewards true (``suboptimal_demos``: per level the demonstrations'
    distance, the trial's, their paired difference, and the trial with the
    rewards replaced by the demonstrations' mean)."""
    if like is not None and not isinstance(like, Policy):
        raise ValueError(f"like takes an icrl.Policy (whose training settings draw the tasks), got {type(like).__name__}")
    if isinstance(policy, Policy):
        if like is not None:
            raise ValueError("like is for policies from outside the project; an icrl.Policy is scored on its own training settings")
        settings, driver, name = policy, None, ""
    else:
        name = protocol.check(policy)
        settings = like if like is not None else Policy()
        driver = protocol._ProtocolDriver(policy, name, settings.image_size)
    return json.loads(settings._core.evaluate_json(str(split), int(tasks), int(seed), source, None if n is None else str(n), pairing, bool(constant_reward), blank_goal, bool(standard_augment), bool(oracles), int(attempts), bool(order_free), bool(ablate_rewards), [float(v) for v in demo_noise], driver, name))
