"""``icrl/Strokes-v0``: write a character whose hidden dynamics map actions to the canvas."""

from typing import Any, Dict, Mapping, Optional, Tuple, Union

import gymnasium
import numpy as np
from gymnasium import spaces

from . import _icrl
from ._config import env_config_json

#: The step token's features, in order.
OBS_LAYOUT = tuple(_icrl.OBS_LAYOUT)
_NEXT_TASKS = ("fresh", "same", "cross", "transfer")
#: The action box ``(x, y, lift)``: what the expert's actions need.
BOX_LOW = np.array([-1.0, -1.0, 0.0], np.float32)
BOX_HIGH = np.array([2.0, 2.0, 1.0], np.float32)


#: How the goal image is offered (``goal_format``): ``"square"`` ``(S, S)``
#: float32 in [0, 1]; ``"channel"`` ``(1, S, S)`` float32, channel first;
#: ``"uint8"`` ``(1, S, S)`` uint8 in [0, 255], what image wrappers and
#: Stable-Baselines3's CNN policies expect.
GOAL_FORMATS = ("square", "channel", "uint8")


def check_goal_format(goal_format: str) -> str:
    if goal_format not in GOAL_FORMATS:
        raise ValueError(f"goal_format must be one of {GOAL_FORMATS}, got {goal_format!r}")
    return goal_format


def goal_space(s: int, goal_format: str) -> spaces.Box:
    """The goal image's space in ``goal_format``."""
    if goal_format == "uint8":
        return spaces.Box(0, 255, (1, s, s), np.uint8)
    return spaces.Box(0.0, 1.0, (1, s, s) if goal_format == "channel" else (s, s), np.float32)


def format_goals(pixels: np.ndarray, goal_format: str) -> np.ndarray:
    """Goal images ``(..., S, S)`` in [0, 1] in ``goal_format`` (a channel
    axis before the last two; uint8 rounds ``255 p``)."""
    if goal_format == "square":
        return pixels
    out = np.expand_dims(pixels, -3)
    if goal_format == "uint8":
        return np.rint(out * 255.0).astype(np.uint8)
    return out


def spaces_of(core, normalize_actions: bool, goal_format: str = "square"):
    """One environment's observation and action spaces for a native core
    (``EnvCore`` or ``VecEnvCore``), as :class:`StrokeEnv` documents them."""
    s = core.image_size
    if normalize_actions:
        low, high = core.step_token_bounds(BOX_LOW.tolist(), BOX_HIGH.tolist())
        token_space = spaces.Box(np.asarray(low, np.float32), np.asarray(high, np.float32), dtype=np.float32)
        action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
    else:
        token_space = spaces.Box(-np.inf, np.inf, (len(OBS_LAYOUT),), np.float32)
        action_space = spaces.Box(BOX_LOW, BOX_HIGH, dtype=np.float32)
    return spaces.Dict({"goal_image": goal_space(s, goal_format), "step_token": token_space}), action_space


def unnormalize(action) -> np.ndarray:
    """Normalized actions (clipped to [-1, 1], any leading axes) in the environment's own units."""
    a = np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)
    return (BOX_LOW + (a + 1.0) * 0.5 * (BOX_HIGH - BOX_LOW)).astype(np.float32)


class StrokeEnv(gymnasium.Env):
    """The Omniglot stroke environment (the Rust ``icrl_env::TaskEnv``).

    Each ``reset`` starts an episode of a task ``(drawing, hidden affine
    dynamics)`` drawn from ``split``; ``options={"task": "same"}`` repeats the
    current task (the in-context trial after a demonstration), ``"cross"`` /
    ``"transfer"`` keep its dynamics with another drawing of the same / another
    character. An episode is ``horizon`` steps; it terminates after the last and
    is never truncated.

    Observation space, ``Dict``:
      - ``goal_image``: ``Box(0, 1, (S, S), float32)``, the goal image with this
        episode's noise (constant through the episode).
      - ``step_token``: ``Box(-inf, inf, (7,), float32)``, ``[a_{t-1} (x, y,
        lift), p_{t-1} (pen x, y on the canvas), r_{t-1}, (t-1)/H]``: zeros at
        reset; after the last step the END token.

    Action space: ``Box([-1, -1, 0], [2, 2, 1], float32)``, ``(x, y, lift)``: the
    pen moves to ``A(x, y)`` (canvas in [0, 1]^2, y downward) inking a segment
    unless ``lift >= 0.5``. Expert actions can leave the unit square; the box
    bounds what they need. The Rust environment takes any finite action.

    With ``normalize_actions=True`` (recommended for RL libraries such as
    Stable-Baselines3, which assume symmetric actions): the action space is
    ``Box(-1, 1, (3,), float32)``, each action is clipped to it and mapped
    affinely onto the box above (so ``lift >= 0`` lifts the pen), and the step
    token gets finite bounds, which hold because every executed action lies in
    the box (computed in Rust from the augmentation ranges). The step token
    still holds the executed action, in the box's units.

    Reward: ``-||(x, y) - a*_t||``, the distance of the action to the expert's.

    Info: ``t``, ``pen`` (canvas position after the step), ``distance`` (minus
    the reward) and ``task`` (where the drawing comes from); with
    ``reveal_dynamics=True`` also ``dynamics`` (rotation in radians, shear, zoom,
    shift) and, after a step, ``expert_action``; ``expert_actions()`` then
    returns the whole expert episode.

    Arguments: ``source`` ("synthetic" or "omniglot"), ``split`` ("train" or
    "test"), ``image_size`` (S), ``horizon`` (H), ``augment`` (True: the paper's
    Table 1; False: none; or a mapping of augmentation settings), ``data`` (the
    Omniglot folder; default ``$OMNIGLOT_DIR``), ``n`` (pool size N: "all" or a
    number of tasks drawn with ``pool_seed``), ``render_mode`` (None or
    "rgb_array"), ``goal_format`` ("square": ``(S, S)`` float32; "channel":
    ``(1, S, S)`` float32; "uint8": ``(1, S, S)`` uint8 in [0, 255], the image
    space that Gymnasium's image wrappers and Stable-Baselines3's CNN
    policies expect).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        source: str = "synthetic",
        split: str = "test",
        image_size: int = 32,
        horizon: int = 50,
        augment: Union[bool, Mapping[str, Any]] = True,
        data: Optional[str] = None,
        n: Union[str, int] = "all",
        pool_seed: int = 0,
        reveal_dynamics: bool = False,
        render_mode: Optional[str] = None,
        render_side: int = 256,
        normalize_actions: bool = False,
        goal_format: str = "square",
    ):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self._core = _icrl.EnvCore(str(source), str(split), env_config_json(image_size, horizon, augment), str(n), int(pool_seed), None if data is None else str(data))
        self.horizon = self._core.horizon
        self.reveal_dynamics = bool(reveal_dynamics)
        self.render_mode = render_mode
        self.render_side = int(render_side)
        self.normalize_actions = bool(normalize_actions)
        self.goal_format = check_goal_format(goal_format)
        self.observation_space, self.action_space = spaces_of(self._core, self.normalize_actions, self.goal_format)
        self._goal: Optional[np.ndarray] = None
        self._expert: Optional[np.ndarray] = None
        self._last_expert: Optional[np.ndarray] = None

    def _obs(self, token) -> Dict[str, np.ndarray]:
        # A new array every call: users keep what an env returns (Gymnasium checks it).
        return {"goal_image": format_goals(self._goal.copy(), self.goal_format), "step_token": np.asarray(token, dtype=np.float32)}

    def _info(self, t: int, pen, distance: Optional[float]) -> Dict[str, Any]:
        info: Dict[str, Any] = {"t": t, "pen": np.asarray(pen, dtype=np.float32), "task": self._core.task_description()}
        if distance is not None:
            info["distance"] = distance
        if self.reveal_dynamics:
            rotation, shear, zoom, shift = self._core.dynamics()
            info["dynamics"] = {"rotation": rotation, "shear": shear, "zoom": zoom, "shift": np.asarray(shift, dtype=np.float32)}
            if self._last_expert is not None:
                info["expert_action"] = self._last_expert
        return info

    def reset(self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None) -> Tuple[Dict[str, np.ndarray], Dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        next_task = options.pop("task", "fresh")
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}: the only option is 'task' ({', '.join(_NEXT_TASKS)})")
        if next_task not in _NEXT_TASKS:
            raise ValueError(f"options['task'] must be one of {_NEXT_TASKS}, got {next_task!r}")
        if seed is not None and not (0 <= int(seed) < 2**64):
            raise ValueError(f"seed must be in [0, 2**64), got {seed}")
        pixels, token = self._core.reset(None if seed is None else int(seed), next_task)
        s = self._core.image_size
        self._goal = np.asarray(pixels, dtype=np.float32).reshape(s, s)
        self._expert = np.asarray(self._core.expert_actions(), dtype=np.float32) if self.reveal_dynamics else None
        self._last_expert = None
        return self._obs(token), self._info(0, (0.0, 0.0), None)

    def step(self, action) -> Tuple[Dict[str, np.ndarray], float, bool, bool, Dict[str, Any]]:
        a = np.asarray(action, dtype=np.float32).reshape(-1)
        if a.shape != (3,):
            raise ValueError(f"an action is (x, y, lift): 3 numbers, got shape {np.shape(action)}")
        if self.normalize_actions:
            a = self.unnormalize(a)
        token, reward, terminated, truncated, t, pen = self._core.step([float(v) for v in a])
        if self._expert is not None:
            self._last_expert = self._expert[t - 1].copy()
        return self._obs(token), float(reward), bool(terminated), bool(truncated), self._info(t, pen, -float(reward))

    def unnormalize(self, action) -> np.ndarray:
        """A normalized action (clipped to [-1, 1]) in the environment's own units."""
        return unnormalize(action)

    def expert_actions(self) -> np.ndarray:
        """The expert's actions of the current episode, ``(H, 3)``; only with ``reveal_dynamics=True``."""
        if not self.reveal_dynamics:
            raise ValueError("the expert's actions reveal the hidden dynamics: make the env with reveal_dynamics=True")
        if self._expert is None:
            raise ValueError("no episode yet: call reset first")
        return self._expert.copy()

    def render(self) -> Optional[np.ndarray]:
        """With ``render_mode="rgb_array"``: the goal image with the strokes written so far, ``(side, side, 3)`` uint8."""
        if self.render_mode is None:
            return None
        side = self.render_side
        return np.frombuffer(self._core.render(side), dtype=np.uint8).reshape(side, side, 3).copy()
