"""``gymnasium.make_vec("icrl/Strokes-v0", num_envs=N)``: N stroke environments stepped in one Rust call."""

from typing import Any, Dict, List, Optional, Tuple, Union

import gymnasium
import numpy as np
from gymnasium.vector.utils import batch_space

from . import _icrl
from ._config import env_config_json
from .env import check_goal_format, format_goals, spaces_of, unnormalize


class StrokeVectorEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` :class:`icrl.StrokeEnv` environments, stepped together in
    Rust (``icrl._icrl.VecEnvCore``): environment ``i`` plays the episodes a
    single ``StrokeEnv`` with the same arguments plays after
    ``reset(seed=seed + i)`` (``seed`` a list: ``seed[i]``), a test checks it
    against ``gymnasium.vector.SyncVectorEnv`` step for step.

    Observations batch the single spaces: ``goal_image`` ``(N, S, S)`` and
    ``step_token`` ``(N, 7)``, float32; rewards ``(N,)`` float32 (the
    single environment's, in float32), terminations and truncations ``(N,)``
    bool. Autoreset is Gymnasium 1.x's next-step mode: the step after an
    environment's last one starts its next episode (a fresh task from its own
    stream), returning the first observation, reward 0 and neither flag.
    ``infos`` is empty: the step, pen and reward are in the step token.

    Arguments are ``StrokeEnv``'s, less the rendering and ``reveal_dynamics``
    (a vectorised learner sees what an agent sees).
    """

    metadata = {"autoreset_mode": gymnasium.vector.AutoresetMode.NEXT_STEP} if hasattr(gymnasium.vector, "AutoresetMode") else {}

    def __init__(
        self,
        num_envs: int = 1,
        source: str = "synthetic",
        split: str = "test",
        image_size: int = 32,
        horizon: int = 50,
        augment: Union[bool, Dict[str, Any]] = True,
        data: Optional[str] = None,
        n: Union[str, int] = "all",
        pool_seed: int = 0,
        normalize_actions: bool = False,
        goal_format: str = "square",
    ):
        self.goal_format = check_goal_format(goal_format)
        self._core = _icrl.VecEnvCore(int(num_envs), str(source), str(split), env_config_json(image_size, horizon, augment), str(n), int(pool_seed), None if data is None else str(data))
        self.num_envs = self._core.num_envs
        self.horizon = self._core.horizon
        self.normalize_actions = bool(normalize_actions)
        self.single_observation_space, self.single_action_space = spaces_of(self._core, self.normalize_actions, self.goal_format)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._s = self._core.image_size

    def _obs(self, goals: bytearray, tokens: bytearray) -> Dict[str, np.ndarray]:
        n, s = self.num_envs, self._s
        return {
            "goal_image": format_goals(np.frombuffer(goals, dtype=np.float32).reshape(n, s, s), self.goal_format),
            "step_token": np.frombuffer(tokens, dtype=np.float32).reshape(n, len(_icrl.OBS_LAYOUT)),
        }

    def reset(self, *, seed: Optional[Union[int, List[int]]] = None, options: Optional[Dict[str, Any]] = None) -> Tuple[Dict[str, np.ndarray], Dict[str, Any]]:
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}: the vector environment takes none")
        if seed is None:
            seeds = None
        elif isinstance(seed, (list, tuple)):
            seeds = [int(v) for v in seed]
        else:
            seeds = [int(seed) + i for i in range(self.num_envs)]
        if seeds is not None and not all(0 <= v < 2**64 for v in seeds):
            raise ValueError(f"seeds must be in [0, 2**64), got {seed}")
        goals, tokens = self._core.reset(seeds)
        return self._obs(goals, tokens), {}

    def step(self, actions) -> Tuple[Dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, Dict[str, Any]]:
        a = np.asarray(actions, dtype=np.float32)
        if a.shape != (self.num_envs, 3):
            raise ValueError(f"actions are (num_envs, 3) = ({self.num_envs}, 3), got shape {np.shape(actions)}")
        if self.normalize_actions:
            a = unnormalize(a)
        goals, tokens, rewards, terminated, truncated = self._core.step(np.ascontiguousarray(a).tobytes())
        obs = self._obs(goals, tokens)
        return obs, np.frombuffer(rewards, dtype=np.float32), np.frombuffer(terminated, dtype=np.bool_), np.frombuffer(truncated, dtype=np.bool_), {}
