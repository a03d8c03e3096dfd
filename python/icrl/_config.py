"""Environment settings as the Rust side reads them (an ``EnvConfig`` as JSON)."""

import json
from typing import Any, Mapping, Optional, Union

#: Every augmentation off: identity dynamics, clean images and actions.
NO_AUGMENT = {"image_noise": 0.0, "stroke_noise": 0.0, "shift_px": 0.0, "zoom": 0.0, "rotation_deg": 0.0, "shear": 0.0}


def env_config_json(image_size: int, horizon: int, augment: Union[bool, Mapping[str, Any]], pen_width: Optional[float] = None) -> str:
    """``augment``: True for the paper's Table 1, False for none, or a mapping of
    the fields of ``AugmentConfig`` (image_noise, stroke_noise, shift_px, zoom,
    rotation_deg, shear; missing fields keep their defaults)."""
    cfg: dict = {"image_size": int(image_size), "horizon": int(horizon)}
    if pen_width is not None:
        cfg["pen_width"] = float(pen_width)
    if augment is False:
        cfg["augment"] = dict(NO_AUGMENT)
    elif augment is not True:
        if not isinstance(augment, Mapping):
            raise ValueError(f"augment must be True, False or a mapping of augmentation settings, got {augment!r}")
        cfg["augment"] = dict(augment)
    return json.dumps(cfg)
