"""The policy protocol: how a model from outside the project (PyTorch, JAX,
an RL library, a hand-written rule) is scored by :func:`icrl.evaluate`.

A policy is any object with these methods (``icrl.Policy`` has them)::

    reset(goal_image, demonstration)  # a new task: the goal image (S, S)
                                      # float32 of the first episode it writes,
                                      # and None (zero-shot) or a list of the
                                      # demonstrated episodes, each a dict with
                                      # goal_image (S, S), actions (H, 3),
                                      # pens (H, 2) and rewards (H,), float32
    act(obs) -> action                # obs as StrokeEnv returns it:
                                      # {"goal_image": (S, S), "step_token": (7,)};
                                      # the action (x, y, lift), 3 finite floats
    end_episode(obs)                  # the observation after the last step
    begin_episode(goal_image)         # another episode in the same context
                                      # (the attempts evaluation)

An optional ``name`` attribute labels its rows (else the class name).
"""

from typing import Any, List, Optional, Sequence

import numpy as np

METHODS = ("reset", "act", "end_episode", "begin_episode")


def check(policy: Any) -> str:
    """The policy's name for the report; a ``ValueError`` naming what is
    missing when ``policy`` does not follow the protocol."""
    missing = [m for m in METHODS if not callable(getattr(policy, m, None))]
    if missing:
        raise ValueError(f"evaluate takes an icrl.Policy or an object with the policy protocol's methods {list(METHODS)} (see icrl.protocol); {type(policy).__name__} lacks {missing}")
    name = getattr(policy, "name", None)
    return name if isinstance(name, str) and name else type(policy).__name__


class _ProtocolDriver:
    """Plays a protocol policy for the native evaluation: numpy in, checked
    actions out. Each failure names the step; the evaluation adds the task
    and the episode."""

    def __init__(self, policy: Any, name: str, image_size: int):
        self._policy = policy
        self._name = name
        self._size = image_size
        self._goal: Optional[np.ndarray] = None
        self._step = 0

    def _image(self, pixels: Sequence[float]) -> np.ndarray:
        return np.asarray(pixels, dtype=np.float32).reshape(self._size, self._size)

    def _call(self, method: str, *args):
        try:
            return getattr(self._policy, method)(*args)
        except Exception as e:
            raise RuntimeError(f"{self._where()}{self._name}.{method} raised {type(e).__name__}: {e}") from e

    def _where(self) -> str:
        return f"step {self._step}: " if self._step else "before the first step: "

    def reset(self, goal: Sequence[float], demos: List[tuple]) -> None:
        self._goal, self._step = self._image(goal), 0
        demonstration = [
            {
                "goal_image": self._image(g),
                "actions": np.asarray(a, dtype=np.float32).reshape(-1, 3),
                "pens": np.asarray(p, dtype=np.float32).reshape(-1, 2),
                "rewards": np.asarray(r, dtype=np.float32),
            }
            for g, a, p, r in demos
        ]
        self._call("reset", self._goal, demonstration or None)

    def begin_episode(self, goal: Sequence[float]) -> None:
        self._goal, self._step = self._image(goal), 0
        self._call("begin_episode", self._goal)

    def act(self, token: Sequence[float]):
        self._step += 1
        out = self._call("act", {"goal_image": self._goal, "step_token": np.asarray(token, dtype=np.float32)})
        try:
            a = np.asarray(out, dtype=np.float32)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{self._where()}{self._name}.act returned {out!r}, not an action (x, y, lift)") from e
        if a.shape != (3,):
            raise ValueError(f"{self._where()}{self._name}.act returned shape {a.shape}; an action (x, y, lift) has shape (3,)")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{self._where()}{self._name}.act returned a non-finite action {a.tolist()}")
        return (float(a[0]), float(a[1]), float(a[2]))

    def end_episode(self, token: Sequence[float]) -> None:
        self._call("end_episode", {"goal_image": self._goal, "step_token": np.asarray(token, dtype=np.float32)})
