"""The trainer's own training sequences as numpy batches (``icrl.data``):
what ``icrl-train`` trains on, for a model trained elsewhere (PyTorch, JAX)."""

import json
import os
from typing import Any, Dict, Iterator, Mapping, Optional, Union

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
      affine map's matrix (row-major) and shift: what tells its task apart,
      never an input of the trained model.

    The attempts context and ``trial_policy = "model"`` are refused: their
    episodes are played by the model being trained before each step.
    """

    def __init__(self, data: Union[None, str, "os.PathLike[str]", Mapping[str, Any]] = None, seed: int = 0):
        self._core = _icrl.DataCore(json.dumps(_section(data)), int(seed))
        self.batch_size, self.episodes, self.horizon, self.image_size, self._dyn = self._core.shape()
        #: The resolved ``[data]`` section, every default filled in.
        self.section: Dict[str, Any] = json.loads(self._core.section_json())

    def __iter__(self) -> Iterator[Dict[str, np.ndarray]]:
        return self

    def __next__(self) -> Dict[str, np.ndarray]:
        images, steps, targets, mask, dynamics = self._core.next_batch()
        b, k, h, s = self.batch_size, self.episodes, self.horizon, self.image_size
        return {
            "images": np.frombuffer(images, dtype=np.float32).reshape(b, k, s, s),
            "steps": np.frombuffer(steps, dtype=np.float32).reshape(b, k, h + 1, len(_icrl.OBS_LAYOUT)),
            "targets": np.frombuffer(targets, dtype=np.float32).reshape(b, k, h, 3),
            "mask": np.frombuffer(mask, dtype=np.float32).reshape(b, k, h),
            "dynamics": np.frombuffer(dynamics, dtype=np.float32).reshape(b, k, self._dyn),
        }


def sequences(data: Union[None, str, "os.PathLike[str]", Mapping[str, Any]] = None, seed: int = 0) -> Sequences:
    """The stream of training batches of ``data`` for a run of seed ``seed`` (:class:`Sequences`)."""
    return Sequences(data, seed)
