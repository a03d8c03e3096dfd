"""Demos from a user's own drawing."""

import json
import os
from typing import Any, Dict, Mapping, Optional, Sequence, Union

import numpy as np

from . import _icrl
from ._config import env_config_json

StrokesLike = Union[str, "os.PathLike[str]", Sequence[Any]]


def _source(strokes: StrokesLike):
    if isinstance(strokes, (str, os.PathLike)):
        return os.fspath(strokes)
    try:
        return [[(float(p[0]), float(p[1])) for p in np.asarray(s, dtype=np.float64).reshape(-1, 2)] for s in strokes]
    except (TypeError, ValueError) as e:
        raise ValueError(f"strokes must be a file path or a list of strokes of (x, y) points: {e}") from None


def _dynamics_spec(dynamics: Union[None, str, Mapping[str, Any]]) -> Optional[str]:
    if dynamics is None or isinstance(dynamics, str):
        return dynamics
    if not isinstance(dynamics, Mapping):
        raise ValueError(f"dynamics must be a spec string, a mapping or None, got {dynamics!r}")
    parts = []
    for key, value in dynamics.items():
        if key == "shift":
            x, y = value
            parts.append(f"shift={float(x)}:{float(y)}")
        else:
            parts.append(f"{key}={float(value)}")
    return ",".join(parts)


def make_demo(
    strokes: StrokesLike,
    dynamics: Union[None, str, Mapping[str, Any]] = None,
    seed: int = 0,
    query: Optional[StrokesLike] = None,
    image_size: int = 32,
    horizon: int = 50,
    augment: Union[bool, Mapping[str, Any]] = True,
) -> Dict[str, Any]:
    """A demo file (as a dict) from your own drawing, as ``icrl-env demo --strokes``.

    ``strokes``: a stroke file (Omniglot's START / x,y,t / BREAK, y upward), an
    SVG file, a JSON file of strokes, or a list of strokes of (x, y) points with
    y downward. The drawing is scaled and centred like an Omniglot drawing and
    resampled to ``horizon`` points. ``dynamics``: ``"rotation=DEG,shear=S,
    zoom=Z,shift=X:Y"`` or a dict of those keys (rotation in degrees, shift in
    canvas units); None draws them from ``seed`` as a task's are. ``query``:
    another drawing to perform under the same dynamics (default: the same one).
    ``seed`` also draws the noise of the goal images and the demonstration.

    Pass the result to :meth:`icrl.Policy.rollout`, or save it with
    ``json.dump`` and run ``icrl-run --demo d.json --png out.png``.
    """
    text = _icrl.make_demo_json(
        _source(strokes),
        env_config_json(image_size, horizon, augment),
        int(seed),
        _dynamics_spec(dynamics),
        None if query is None else _source(query),
    )
    return json.loads(text)
