"""RL from scratch on the stroke environment: Stable-Baselines3's PPO on
`icrl/Strokes-v0`, with no demonstration and no in-context learning, scored
on the held-out tasks the in-context learners are scored on.

    python examples/sb3/ppo.py --steps 300000 --out runs/sb3-ppo --summary docs/results/sb3-ppo/summary.json

The environment is offered as SB3 expects: actions normalised to [-1, 1]
(`normalize_actions=True`) and the goal image as a uint8 image with a
channel axis (`goal_format="uint8"`), so that SB3 treats it as an image.
Its NatureCNN needs 36 x 36 pixels or more, so the goal's 32 x 32 go through
the small CNN below (two stride-2 convolutions), concatenated with the step
token. Each environment draws a fresh task (a training glyph under fresh
hidden dynamics) at every reset, so PPO must learn one policy for all tasks
from the goal image and its own step tokens and rewards.

Writes `curve.png` (the mean return of the rollouts' finished episodes
against environment steps, beside the mean policy's and the expert's) and
`summary.json` (the curve, the wall time, and `icrl.evaluate`'s report of
the final policy, played deterministically through the policy protocol on
200 held-out tasks of seed 7).

Needs stable-baselines3 (with torch), matplotlib, and the `icrl` package.
"""

import argparse
import json
import os
import time

import gymnasium
import numpy as np
import torch
import torch.nn as nn
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

import icrl
from icrl.env import format_goals


class SmallGoalCnn(BaseFeaturesExtractor):
    """Goal image (1, 32, 32) uint8 -> 2 strided convolutions -> 128
    features, concatenated with the 7 step-token features."""

    def __init__(self, space, features=128):
        super().__init__(space, features + space["step_token"].shape[0])
        self.cnn = nn.Sequential(
            nn.Conv2d(1, 16, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(16, 32, 3, stride=2, padding=1), nn.ReLU(),
            nn.Flatten(),
        )
        with torch.no_grad():
            flat = self.cnn(torch.zeros(1, *space["goal_image"].shape)).shape[1]
        self.proj = nn.Sequential(nn.Linear(flat, features), nn.ReLU())

    def forward(self, obs):
        # SB3 scales uint8 image spaces to [0, 1] before the extractor.
        return torch.cat([self.proj(self.cnn(obs["goal_image"])), obs["step_token"]], 1)


class Curve(BaseCallback):
    """The mean return of the episodes finished in each rollout."""

    def __init__(self):
        super().__init__()
        self.points, self.returns, self.t0 = [], [], time.monotonic()

    def _on_step(self):
        for info in self.locals["infos"]:
            if "episode" in info:
                self.returns.append(info["episode"]["r"])
        return True

    def _on_rollout_end(self):
        if self.returns:
            self.points.append((self.num_timesteps, float(np.mean(self.returns)), time.monotonic() - self.t0))
            print(f"{self.num_timesteps} steps: mean return {self.points[-1][1]:.3f} "
                  f"({self.num_timesteps / self.points[-1][2]:.0f} steps/s)", flush=True)
        self.returns = []


class Protocol:
    """The trained PPO policy under `icrl.protocol`: it reads the goal image
    and the step token and ignores any demonstration (it learned none)."""

    def __init__(self, model, name):
        self.model, self.name = model, name

    def reset(self, goal_image, demonstration=None):
        pass

    def begin_episode(self, goal_image):
        pass

    def end_episode(self, obs):
        pass

    def act(self, obs):
        o = {"goal_image": format_goals(np.asarray(obs["goal_image"], np.float32), "uint8"),
             "step_token": np.asarray(obs["step_token"], np.float32)}
        a, _ = self.model.predict(o, deterministic=True)
        return icrl.env.unnormalize(a)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=300_000)
    ap.add_argument("--envs", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", required=True)
    ap.add_argument("--summary", help="also write summary.json here")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    os.makedirs(a.out, exist_ok=True)
    env = make_vec_env(
        lambda: gymnasium.make("icrl/Strokes-v0", split="train", normalize_actions=True, goal_format="uint8"),
        n_envs=a.envs, seed=a.seed,
    )
    model = PPO("MultiInputPolicy", env, seed=a.seed, verbose=0,
                policy_kwargs={"features_extractor_class": SmallGoalCnn})
    curve = Curve()
    t0 = time.monotonic()
    model.learn(total_timesteps=a.steps, callback=curve)
    train_s = time.monotonic() - t0
    model.save(os.path.join(a.out, "ppo.zip"))

    report = icrl.evaluate(Protocol(model, "sb3-ppo"), tasks=200, split="test", seed=7)
    horizon = icrl.StrokeEnv().horizon
    mean_policy = next(r for r in report["rows"] if r["policy"] == "mean")["zero_shot"]["mean"]
    summary = {
        "format": "icrl-sb3-ppo", "version": 1, "seed": a.seed, "steps": a.steps, "envs": a.envs,
        "train_s": train_s, "sb3": __import__("stable_baselines3").__version__, "torch": torch.__version__,
        "curve": [{"steps": s, "mean_return": r, "elapsed_s": e} for s, r, e in curve.points],
        "horizon": horizon, "report": report,
    }
    text = json.dumps(summary, indent=1) + "\n"
    for path in filter(None, (os.path.join(a.out, "summary.json"), a.summary)):
        os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
        with open(path + ".tmp", "w") as f:
            f.write(text)
        os.replace(path + ".tmp", path)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    xs, ys = [p[0] for p in curve.points], [p[1] for p in curve.points]
    ax.plot(xs, ys, label="PPO, mean return of finished episodes (training tasks)")
    ax.axhline(-mean_policy * horizon, color="grey", ls="--", label="mean policy (held out)")
    ax.axhline(0.0, color="black", lw=0.8, label="expert")
    ax.set_xlabel("environment steps")
    ax.set_ylabel(f"episode return (sum of {horizon} rewards)")
    ax.set_title(f"Stable-Baselines3 PPO, {a.envs} environments, seed {a.seed}")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    png = os.path.join(os.path.dirname(a.summary) if a.summary else a.out, "curve.png")
    fig.savefig(png)
    row = report["rows"][0]
    print(json.dumps({"zero_shot": row["zero_shot"], "one_shot": row["one_shot"], "mean_policy": mean_policy, "train_s": train_s}))


if __name__ == "__main__":
    main()
