import json

import numpy as np
import pytest

import icrl
from conftest import FIXTURES, cli


def test_make_demo_equals_the_cli_for_a_stroke_file_and_an_svg(tmp_path):
    for name in ("a.txt", "a.svg", "x.json"):
        out = tmp_path / f"{name}.demo.json"
        cli("icrl-env", "demo", "--strokes", str(FIXTURES / name), "--dynamics", "rotation=25,zoom=0.9,shear=0.1,shift=0.01:-0.02", "--seed", "4", "--out", str(out))
        rust = json.loads(out.read_text())
        ours = icrl.make_demo(FIXTURES / name, dynamics={"rotation": 25, "zoom": 0.9, "shear": 0.1, "shift": (0.01, -0.02)}, seed=4)
        assert ours["query"] == rust["query"]
        assert ours["demonstration"] == rust["demonstration"]


def test_a_list_of_strokes_becomes_a_demo_the_policy_writes():
    # A "T": the bar, then the stem; y downward.
    strokes = [[(10, 10), (50, 10)], np.array([[30, 10], [30, 60]])]
    demo = icrl.make_demo(strokes, seed=1, query=[[(10, 10), (10, 60), (40, 60)]])
    assert demo["horizon"] == 50 and sum(demo["query"]["target"]["lifts"]) == 1
    out = icrl.Policy().rollout(demo)
    assert np.isfinite(out["distance"])
    # The same drawing and seed give the same demo; dynamics drawn from the seed.
    assert icrl.make_demo(strokes, seed=1, query=[[(10, 10), (10, 60), (40, 60)]]) == demo
    assert icrl.make_demo(strokes, seed=2)["query"]["dynamics"] != demo["query"]["dynamics"]


@pytest.mark.parametrize(
    "strokes, message",
    [
        ([], "empty"),
        ([[(1.0, 1.0)]], "single point"),
        ([[(0.0, 0.0), (float("nan"), 1.0)]], "not a finite"),
        ([[(0.0, 0.0), (1e300, 1.0)]], "absurdly large"),
        ([[(0, 0, 0)]], "list of strokes"),
    ],
)
def test_bad_drawings_raise_value_errors(strokes, message):
    with pytest.raises(ValueError, match=message):
        icrl.make_demo(strokes)


def test_bad_files_and_dynamics_raise(tmp_path):
    junk = tmp_path / "junk.dat"
    junk.write_text("hello")
    with pytest.raises(ValueError, match="nothing parseable"):
        icrl.make_demo(junk)
    with pytest.raises(FileNotFoundError):
        icrl.make_demo(tmp_path / "none.svg")
    with pytest.raises(ValueError, match="unknown key"):
        icrl.make_demo(FIXTURES / "a.txt", dynamics="tilt=3")
