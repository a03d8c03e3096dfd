"""In-context reinforcement learning on the Omniglot stroke environment.

- :class:`StrokeEnv`: the environment as a ``gymnasium.Env``, registered as
  ``icrl/Strokes-v0`` (``gymnasium.make("icrl/Strokes-v0")``); N of them
  stepped in one Rust call: :class:`StrokeVectorEnv`
  (``gymnasium.make_vec("icrl/Strokes-v0", num_envs=N)``).
- :class:`Policy`: an exported ICRL model run by the tract runtime (the shipped
  default model when no path is given): whole demo rollouts, or step by step
  inside your own loop.
- :mod:`icrl.data`: the trainer's training sequences as numpy batches
  (``icrl.data.sequences(config, seed)``), byte for byte ``icrl-train``'s.
- :func:`make_demo`: a demo from your own drawing (stroke file, SVG, JSON or a
  list of strokes), the same as ``icrl-env demo --strokes``.
- :func:`evaluate`: the closed-loop evaluation of ``icrl-run eval --json``,
  of an ``icrl.Policy`` or of any policy that follows :mod:`icrl.protocol`
  (a model from PyTorch, JAX or an RL library).

Everything is computed by the project's Rust crates (the native module
``icrl._icrl``); this package turns their values into numpy arrays and
Gymnasium's types. Errors from Rust arrive as ``ValueError`` (bad input),
``OSError`` / ``FileNotFoundError`` (files) or ``RuntimeError``, with the Rust
message.
"""

from . import _icrl, data, protocol
from .demo import make_demo
from .env import StrokeEnv
from .vector_env import StrokeVectorEnv
from .policy import Policy, UnsealedModelWarning, evaluate

__version__ = _icrl.VERSION
__all__ = ["StrokeEnv", "StrokeVectorEnv", "Policy", "UnsealedModelWarning", "make_demo", "evaluate", "protocol", "data", "__version__"]


def _register() -> None:
    import gymnasium

    if "icrl/Strokes-v0" not in gymnasium.registry:
        gymnasium.register(id="icrl/Strokes-v0", entry_point="icrl.env:StrokeEnv", vector_entry_point="icrl.vector_env:StrokeVectorEnv")


_register()
