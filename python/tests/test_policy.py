import json

import numpy as np
import pytest

import icrl
from conftest import ROOT, cli, cli_json

DEMO = ROOT / "examples" / "demo.json"


def test_the_default_policy_rolls_out_the_example_demo_as_the_cli_does():
    rust = json.loads(cli("icrl-run", "--demo", str(DEMO)))
    out = icrl.Policy().rollout(DEMO)
    assert out["actions"].shape == (50, 3) and out["actions"].dtype == np.float32
    np.testing.assert_allclose(out["actions"], np.asarray(rust["actions"], np.float32), atol=1e-6, rtol=0)
    np.testing.assert_allclose(out["pens"], np.asarray(rust["pens"], np.float32), atol=1e-6, rtol=0)
    assert abs(out["distance"] - rust["distance"]) <= 1e-6
    # A dict works as well as a path.
    again = icrl.Policy().rollout(json.loads(DEMO.read_text()))
    np.testing.assert_array_equal(again["actions"], out["actions"])


def test_the_step_interface_reproduces_the_rollout_token_for_token():
    demo = json.loads(DEMO.read_text())
    policy = icrl.Policy()
    ref = policy.rollout(demo)
    s = policy.image_size
    policy.reset(np.asarray(demo["query"]["goal_image"]).reshape(s, s), demo["demonstration"])
    assert policy.context_tokens == 1 + 50 + 1 + 1  # demo episode (image, 50 steps, END) and the query's image
    obs = np.zeros(7, np.float32)
    h = policy.horizon
    for t in range(h):
        a = policy.act({"step_token": obs})
        np.testing.assert_allclose(a, ref["actions"][t], atol=1e-6, rtol=0)
        # Feed back what the rollout executed: the same closed loop.
        obs = np.array([*ref["actions"][t], *ref["pens"][t], ref["rewards"][t], (t + 1) / h], np.float32)


def test_one_shot_in_a_gymnasium_loop_beats_zero_shot():
    env = icrl.StrokeEnv(split="test", reveal_dynamics=True)
    policy = icrl.Policy()
    zero, one = [], []
    for k in range(6):
        # Episode 1: the expert demonstrates; the policy writes the same task zero-shot and then one-shot.
        obs, _ = env.reset(seed=100 + k)
        demo = {"goal_image": obs["goal_image"], "actions": [], "pens": [], "rewards": []}
        for a in env.expert_actions():
            obs, reward, _, _, info = env.step(a)
            demo["actions"].append(a)
            demo["pens"].append(info["pen"])
            demo["rewards"].append(reward)
        for demonstration, record in ((None, zero), (demo, one)):
            obs, _ = env.reset(options={"task": "same"})
            policy.reset(obs["goal_image"], demonstration)
            total, terminated = 0.0, False
            while not terminated:
                obs, reward, terminated, _, info = env.step(policy.act(obs))
                total += info["distance"]
            record.append(total / env.horizon)
    assert np.mean(one) < 0.5 * np.mean(zero), (one, zero)


def test_evaluate_returns_what_icrl_run_eval_prints():
    rust = cli_json("icrl-run", "eval", "--tasks", "8", "--seed", "3", "--json")
    ours = icrl.evaluate(icrl.Policy(), tasks=8, seed=3)
    assert ours["rows"][0]["policy"] == rust["rows"][0]["policy"]
    assert [r["policy"] for r in ours["rows"]] == [r["policy"] for r in rust["rows"]]
    for a, b in zip(ours["rows"], rust["rows"]):
        for ep in ("zero_shot", "one_shot"):
            if b[ep] is None:
                assert a[ep] is None
            else:
                assert abs(a[ep]["mean"] - b[ep]["mean"]) <= 1e-9


def test_evaluate_adds_the_no_goal_image_row_and_refuses_unknown_blanking():
    rust = cli_json("icrl-run", "eval", "--tasks", "4", "--seed", "3", "--blank-goal", "trial", "--json")
    ours = icrl.evaluate(icrl.Policy(), tasks=4, seed=3, blank_goal="trial")
    assert ours["rows"][1]["policy"].endswith("(goal image blanked: trial)")
    assert abs(ours["rows"][1]["one_shot"]["mean"] - rust["rows"][1]["one_shot"]["mean"]) <= 1e-9
    with pytest.raises(ValueError, match="expected `trial` or `all`"):
        icrl.evaluate(icrl.Policy(), tasks=4, blank_goal="half")


def test_evaluate_can_draw_held_out_tasks_under_the_standard_augmentations():
    rust = cli_json("icrl-run", "eval", "--tasks", "4", "--seed", "3", "--standard-augment", "--json")
    ours = icrl.evaluate(icrl.Policy(), tasks=4, seed=3, standard_augment=True)
    assert ours["augment"] == rust["augment"]
    assert ours["augment"]["rotation_deg"] == 360.0 and ours["augment"]["shear"] == 0.4
    assert abs(ours["rows"][0]["one_shot"]["mean"] - rust["rows"][0]["one_shot"]["mean"]) <= 1e-9


def test_evaluate_adds_the_drawing_order_oracles_as_the_cli_does():
    rust = cli_json("icrl-run", "eval", "--tasks", "4", "--seed", "3", "--pairing", "transfer", "--oracles", "--json")
    ours = icrl.evaluate(icrl.Policy(), tasks=4, seed=3, pairing="transfer", oracles=True)
    names = [r["policy"] for r in ours["rows"]]
    assert names[-5:] == ["order-blind", "order-mean", "order-demo", "order-search", "order-canonical"]
    for a, b in zip(ours["rows"], rust["rows"]):
        assert a["policy"] == b["policy"] and abs(a["one_shot"]["mean"] - b["one_shot"]["mean"]) <= 1e-9
    # Told the trial's ink and dynamics, searching by reward beats the blind median.
    assert ours["rows"][-2]["one_shot"]["mean"] < ours["rows"][-5]["one_shot"]["mean"]


def test_evaluate_plays_own_attempts_as_the_cli_does():
    rust = cli_json("icrl-run", "eval", "--tasks", "3", "--seed", "2", "--attempts", "2", "--json")
    ours = icrl.evaluate(icrl.Policy(), tasks=3, seed=2, attempts=2)
    names = [c["policy"] for c in ours["attempts"]]
    assert names[1:] == ["reward-trilateration", "reward-image", "reward-continuity", "reward-ink", "mean",
                         f"{names[0]} then reward-continuity"]
    for a, b in zip(ours["attempts"], rust["attempts"]):
        assert len(a["distance"]) == 2
        for x, y in zip(a["distance"], b["distance"]):
            assert abs(x["mean"] - y["mean"]) <= 1e-9
    # Attempt 1 is the zero-shot episode of the same tasks.
    assert abs(ours["attempts"][0]["distance"][0]["mean"] - ours["rows"][0]["zero_shot"]["mean"]) <= 1e-9
    # The shipped model's block holds two episodes: three attempts are refused.
    with pytest.raises(ValueError, match="block_size"):
        icrl.evaluate(icrl.Policy(), tasks=2, attempts=3)


def test_the_shipped_attempts_model_plays_its_attempts_as_the_cli_does():
    demo = ROOT / "examples" / "demo.json"
    rust = cli_json("icrl-run", "--demo", str(demo), "--attempts", "4", "--json")
    ours = icrl.Policy(shipped="attempts").attempts(demo, attempts=4)
    assert len(ours) == 4
    for a, b in zip(ours, rust):
        assert a["actions"].shape == (50, 3)
        assert abs(a["distance"] - b["distance"]) <= 1e-9
    # It learns from its rewards: the fourth attempt beats the first.
    assert ours[3]["distance"] < ours[0]["distance"]
    with pytest.raises(ValueError, match="holds 1 to 4"):
        icrl.Policy(shipped="attempts").attempts(demo, attempts=5)
    with pytest.raises(ValueError, match="shipped models"):
        icrl.Policy(shipped="nope")


def test_evaluate_prompts_with_suboptimal_demonstrations_and_ablates_the_rewards():
    rust = cli_json("icrl-run", "eval", "--tasks", "3", "--seed", "2", "--demo-noise", "0.2", "--json")
    ours = icrl.evaluate(icrl.Policy(), tasks=3, seed=2, demo_noise=[0.2])
    (a,), (b,) = ours["suboptimal_demos"], rust["suboptimal_demos"]
    for key in ("demonstration", "trial", "trial_rewards_replaced"):
        assert abs(a[key]["mean"] - b[key]["mean"]) <= 1e-9
    assert a["trial"]["mean"] < a["demonstration"]["mean"]
    ablated = icrl.evaluate(icrl.Policy(), tasks=2, seed=2, attempts=2, ablate_rewards=True)
    assert "rewards replaced" in ablated["attempts_rewards_replaced"]["policy"]


def test_bad_models_demos_and_observations_raise_python_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.onnx"):
        icrl.Policy(tmp_path / "missing.onnx")
    cut = tmp_path / "cut.onnx"
    cut.write_bytes((ROOT / "models" / "tiny-synthetic" / "model.onnx").read_bytes()[:5000])
    with pytest.raises(ValueError, match="cut.onnx"):
        icrl.Policy(cut)
    maml = ROOT / "models" / "maml-tiny-synthetic" / "model.onnx"
    with pytest.raises(ValueError, match="icrl-run maml"):
        icrl.Policy(maml)
    policy = icrl.Policy()
    with pytest.raises(ValueError, match="version"):
        policy.rollout({"format": "icrl-demo", "version": 9})
    with pytest.raises(ValueError, match="pixels"):
        policy.reset(np.zeros((8, 8)))
    policy.reset(np.zeros((32, 32)))
    with pytest.raises(ValueError, match="step token"):
        policy.act(np.zeros(5))
    with pytest.raises(ValueError, match="non-finite"):
        policy.act(np.full(7, np.nan))
    with pytest.raises(ValueError, match="missing"):
        policy.reset(np.zeros((32, 32)), {"goal_image": np.zeros((32, 32))})


def _metadata_entry(key: bytes, value: bytes) -> bytes:
    """A top-level ONNX ``metadata_props`` entry as protobuf (short strings)."""
    inner = b"\x0a" + bytes([len(key)]) + key + b"\x12" + bytes([len(value)]) + value
    return bytes([(14 << 3) | 2, len(inner)]) + inner


def _unsealed_copy(tmp_path):
    """The shipped model without its seal: the file as exported before sealing."""
    data = (ROOT / "models" / "tiny-synthetic" / "model.onnx").read_bytes()
    marker = _metadata_entry(b"icrl.integrity", b"sha256-trailer-v1")
    digest_len = len(_metadata_entry(b"icrl.digest", b"0" * 64))
    assert data.startswith(marker), "the shipped model is sealed"
    path = tmp_path / "old.onnx"
    path.write_bytes(data[len(marker):-digest_len])
    return path


def test_an_unsealed_model_warns_and_is_refused_where_the_seal_is_required(tmp_path, monkeypatch):
    old = _unsealed_copy(tmp_path)
    monkeypatch.delenv("ICRL_REQUIRE_SEAL", raising=False)
    with pytest.warns(icrl.UnsealedModelWarning, match="old.onnx carries no integrity seal"):
        policy = icrl.Policy(old)
    assert policy.info["digest"] is None
    # The same file computes what the sealed one does: only the seal is missing.
    np.testing.assert_array_equal(policy.rollout(DEMO)["actions"], icrl.Policy().rollout(DEMO)["actions"])
    with pytest.raises(ValueError, match="no integrity seal"):
        icrl.Policy(old, require_seal=True)
    monkeypatch.setenv("ICRL_REQUIRE_SEAL", "1")
    with pytest.raises(ValueError, match="no integrity seal"):
        icrl.Policy(old)
    # A sealed file loads under the requirement, silently.
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert icrl.Policy(ROOT / "models" / "tiny-synthetic" / "model.onnx", require_seal=True).info["digest"]
    monkeypatch.setenv("ICRL_REQUIRE_SEAL", "maybe")
    with pytest.raises(ValueError, match="ICRL_REQUIRE_SEAL"):
        icrl.Policy(old)
