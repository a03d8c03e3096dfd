"""Seeded odd values at every entry point of the Python package.

Each case calls one entry point (Policy, rollout, reset, act, make_demo,
StrokeEnv, reset, step, evaluate) with arguments drawn from a list of odd
values (NaN, infinities, wrong shapes and types, huge integers, damaged
demo files and model bytes). A case passes when the call returns or raises
one of the package's documented errors (ValueError, TypeError, OSError,
RuntimeError, with Rust's message, Python's own KeyError / OverflowError /
IndexError on a wrong-typed argument, or Gymnasium's error on a bad seed); it fails when a Rust panic crosses the boundary
(pyo3's PanicException, a BaseException) or anything else escapes.
"""

import copy
import json
import warnings

import gymnasium
import numpy as np
import pytest

import icrl
from conftest import ROOT

DEMO = json.loads((ROOT / "examples" / "demo.json").read_text())
MODEL = (ROOT / "models" / "tiny-synthetic" / "model.onnx").read_bytes()
# Gymnasium's own error is what its seeding raises on a seed that is not an integer.
ALLOWED = (
    ValueError, TypeError, OSError, RuntimeError, KeyError, OverflowError, IndexError,
    gymnasium.error.Error,
)
ODD = [
    float("nan"), float("inf"), -float("inf"), -1, 0, 2**70, -(2**70), 1e-300, "", "abc", None,
    [], [[1, 2]], {}, {"x": 1}, True, np.zeros(0), np.full(7, np.nan), np.zeros((3, 3, 3)),
]


def _odd(rng):
    return copy.deepcopy(ODD[rng.integers(len(ODD))])


def _mutated_demo(rng):
    demo = copy.deepcopy(DEMO)
    for _ in range(1 + rng.integers(3)):
        node, key = demo, None
        # Walk a random path into the demo, then replace what is there.
        for _ in range(1 + rng.integers(4)):
            if isinstance(node, dict) and node:
                key = list(node)[rng.integers(len(node))]
            elif isinstance(node, list) and node:
                key = int(rng.integers(len(node)))
            else:
                break
            if not isinstance(node[key], (dict, list)) or rng.random() < 0.3:
                break
            node = node[key]
        if key is not None:
            node[key] = _odd(rng)
    return demo


def _call(case, rng, tmp_path):
    kind = case % 8
    if kind == 0:
        data = bytearray(MODEL)
        for _ in range(1 + rng.integers(3)):
            i = int(rng.integers(len(data)))
            data[i] = int(rng.integers(256))
        if rng.random() < 0.3:
            data = data[: int(rng.integers(len(data)))]
        path = tmp_path / f"m{case}.onnx"
        path.write_bytes(bytes(data))
        icrl.Policy(path, require_seal=bool(rng.integers(2)))
    elif kind == 1:
        icrl.Policy().rollout(_mutated_demo(rng))
    elif kind == 2:
        policy = icrl.Policy()
        goal = _odd(rng) if rng.random() < 0.5 else np.full((32, 32), _odd(rng), dtype=object)
        policy.reset(goal, _mutated_demo(rng)["demonstration"] if rng.random() < 0.5 else _odd(rng))
    elif kind == 3:
        policy = icrl.Policy()
        policy.reset(np.zeros((32, 32)))
        obs = np.zeros(7, np.float32)
        obs[rng.integers(7)] = [np.nan, np.inf, -np.inf, 1e30][rng.integers(4)]
        policy.act(_odd(rng) if rng.random() < 0.5 else {"step_token": obs})
    elif kind == 4:
        strokes = [[[0.0, 0.0], [1.0, 1.0]], [[0.5, 0.0], [0.5, 1.0]]]
        if rng.random() < 0.5:
            strokes[rng.integers(2)][rng.integers(2)][rng.integers(2)] = _odd(rng)
        else:
            strokes = _odd(rng)
        dynamics = _odd(rng) if rng.random() < 0.5 else {"rotation": _odd(rng)}
        icrl.make_demo(strokes, dynamics=dynamics)
    elif kind == 5:
        icrl.StrokeEnv(**{["image_size", "horizon", "normalize_actions"][rng.integers(3)]: _odd(rng)})
    elif kind == 6:
        env = icrl.StrokeEnv()
        env.reset(seed=_odd(rng) if rng.random() < 0.5 else int(rng.integers(100)))
        action = np.zeros(3, np.float32)
        action[rng.integers(3)] = float(ODD[rng.integers(3)])
        env.step(_odd(rng) if rng.random() < 0.5 else action)
    else:
        arg = ["tasks", "split", "seed", "n", "pairing", "blank_goal", "attempts"][rng.integers(7)]
        icrl.evaluate(icrl.Policy(), **{"tasks": 2, arg: _odd(rng)})


@pytest.mark.parametrize("block", range(4))
def test_odd_values_at_the_boundary_raise_python_errors_never_a_panic(block, tmp_path):
    rng = np.random.default_rng(2026 + block)
    outcomes = {"returned": 0, "raised": 0}
    for case in range(block * 40, block * 40 + 40):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                _call(case, rng, tmp_path)
            outcomes["returned"] += 1
        except ALLOWED:
            outcomes["raised"] += 1
        except BaseException as e:  # noqa: BLE001 - a panic is a BaseException
            pytest.fail(f"case {case}: {type(e).__name__} crossed the boundary: {e}")
    assert outcomes["raised"] > 0, outcomes
