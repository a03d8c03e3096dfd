"""The trainer's own training sequences as numpy batches (``icrl.data``):
what ``icrl-train`` trains on, for a model trained elsewhere (PyTorch, JAX)."""

import json
import os
from typing import Any, Callable, Dict, Iterator, Mapping, Optional, Union

import numpy as np

from . import _icrl


def _section(data: Union[None, str, "os.PathLike[str]", Mapping[str, Any]]) -> Dict[str, Any]:
    """The ``[data]`` table: a mapping, or read from a training config (TOML)."""
    if data is None:
        return {}
    if isinstance(data, Mapping):
        return dict(data)
    path = os.fspath(data)
    try:
        import tomllib  # Python 3.11+
    except ImportError as e:
        raise ValueError(f"reading {path} needs Python 3.11's tomllib: pass the [data] table as a dict instead") from e
    with open(path, "rb") as f:
        config = tomllib.load(f)
    return dict(config.get("data", {}))


class Sequences:
    """An endless, seeded stream of the trainer's training batches.

    ``data`` is a training config's ``[data]`` table (a dict, or the path of
    a TOML config such as ``trainer/configs/tiny.toml``); ``seed`` the run's
    seed. The stream is the one ``icrl-train`` draws for that config and seed,
    byte for byte (``icrl-train --data-digest N`` prints its digests; a test
    compares). Each batch is a dict of float32 arrays:

    - ``images`` ``(B, K, S, S)``: each episode's goal image;
    - ``steps`` ``(B, K, H + 1, 7)``: each episode's step tokens ``o_1..o_H``
      and its END token (``icrl.protocol`` and the README's token layout);
    - ``targets`` ``(B, K, H, 3)``: the action each step is trained towards;
    - ``mask`` ``(B, K, H)``: 1 where the loss counts;
    - ``dynamics`` ``(B, K, 6)``: each episode's hidden dynamics as the
      affine map's matrix (row-major) and shift, never an input of the
      trained model;
    - ``task_ids`` ``(B, K)`` uint64: each episode's task key (its drawing
      and dynamics, hashed; equal for the same task in any batch), so that a
      user can count the distinct tasks seen or hold some out.

    Where the model being trained plays some episodes itself (the attempts
    context, ``sequence.context = "attempts"``; on-policy trials,
    ``trial_policy = "model"``), ``player`` plays them, as ``icrl-train``
    plays them with its model before each step: a callable
    ``player(episode, step, context) -> actions`` with ``context`` a dict of

    - ``sequences``: the indices (into the batch) of the sequences played;
    - ``images`` ``(n, K, S, S)``: their goal images;
    - ``steps`` ``(n, K, H + 1, 7)``: their tokens as played so far: every
      episode before ``episode`` (END token included), then this episode's
      tokens up to ``step``, whose observation the actions answer; zeros
      after it (never the builder's own tokens of the episodes to come).

    It returns the ``(n, 3)`` actions ``(x, y, lift)`` to execute (the
    environment adds the attempts' exploration noise). The attempts context
    plays every episode in order; episodes that the probing teacher executes
    (``attempt_teacher = "trilateration"``) are not asked for, and their
    tokens appear in the later episodes' context. On-policy trials play the
    last episode of the first ``round(model_trial_share * B)`` sequences.
    Each played episode's targets are the expert's points (the teacher's
    where it probes); the rest of the batch is the stream's, as without a
    player.
    """

    def __init__(
        self,
        data: Union[None, str, "os.PathLike[str]", Mapping[str, Any]] = None,
        seed: int = 0,
        player: Optional[Callable[[int, int, Dict[str, Any]], Any]] = None,
    ):
        self._core = _icrl.DataCore(json.dumps(_section(data)), int(seed))
        self.batch_size, self.episodes, self.horizon, self.image_size, self._dyn = self._core.shape()
        #: The resolved ``[data]`` section, every default filled in.
        self.section: Dict[str, Any] = json.loads(self._core.section_json())
        #: Whether some episodes of each batch are the player's.
        self.needs_player: bool = self._core.needs_player()
        if self.needs_player and player is None:
            raise ValueError(
                "this [data] section has episodes played by the model being trained "
                "(the attempts context or trial_policy = \"model\"): pass player=, "
                "a callable (episode, step, context) -> (n, 3) actions"
            )
        if player is not None and not callable(player):
            raise ValueError(f"player must be callable, got {type(player).__name__}")
        self._player = player

    def _raw_player(self, episode: int, step: int, sequences, images: bytearray, steps: bytearray) -> bytes:
        n, k, h, s = len(sequences), self.episodes, self.horizon, self.image_size
        context = {
            "sequences": list(sequences),
            "images": np.frombuffer(images, dtype=np.float32).reshape(n, k, s, s),
            "steps": np.frombuffer(steps, dtype=np.float32).reshape(n, k, h + 1, len(_icrl.OBS_LAYOUT)),
        }
        actions = np.asarray(self._player(episode, step, context), dtype=np.float32)
        if actions.shape != (n, 3):
            raise ValueError(f"the player returned actions of shape {actions.shape}, not ({n}, 3) (x, y, lift per sequence)")
        return actions.astype("<f4").tobytes()

    def __iter__(self) -> Iterator[Dict[str, np.ndarray]]:
        return self

    def __next__(self) -> Dict[str, np.ndarray]:
        player = self._raw_player if self._player is not None else None
        (images, steps, targets, mask, dynamics), task_ids = self._core.next_batch(player)
        b, k, h, s = self.batch_size, self.episodes, self.horizon, self.image_size
        return {
            "images": np.frombuffer(images, dtype=np.float32).reshape(b, k, s, s),
            "steps": np.frombuffer(steps, dtype=np.float32).reshape(b, k, h + 1, len(_icrl.OBS_LAYOUT)),
            "targets": np.frombuffer(targets, dtype=np.float32).reshape(b, k, h, 3),
            "mask": np.frombuffer(mask, dtype=np.float32).reshape(b, k, h),
            "dynamics": np.frombuffer(dynamics, dtype=np.float32).reshape(b, k, self._dyn),
            "task_ids": np.array(task_ids, dtype=np.uint64).reshape(b, k),
        }


def sequences(
    data: Union[None, str, "os.PathLike[str]", Mapping[str, Any]] = None,
    seed: int = 0,
    player: Optional[Callable[[int, int, Dict[str, Any]], Any]] = None,
) -> Sequences:
    """The stream of training batches of ``data`` for a run of seed ``seed``,
    its model-played episodes played by ``player`` (:class:`Sequences`)."""
    return Sequences(data, seed, player)
