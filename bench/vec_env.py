"""Environment steps per second of the vectorised stroke environment
(icrl.StrokeVectorEnv: N environments in one Rust call) beside
gymnasium.vector.SyncVectorEnv over N icrl.StrokeEnv, in the same run, with
resets (goal images rendered) included: each round plays 3 episodes of every
environment (150 vector steps), random actions drawn beforehand.

    python bench/vec_env.py [N ...]        (default 1 64 1024; needs the icrl package)

Prints one line per N and kind, the median of 3 rounds, and the ratio.
"""

import statistics
import sys
import time

import gymnasium
import numpy as np

import icrl


def rate(env, n, steps, rounds=3):
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 2, (steps, n, 3)).astype(np.float32)
    out = []
    for r in range(rounds):
        env.reset(seed=r)
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        out.append(steps * n / (time.perf_counter() - t0))
    return statistics.median(out)


def main():
    sizes = [int(v) for v in sys.argv[1:]] or [1, 64, 1024]
    steps = 3 * 50
    for n in sizes:
        ours = rate(icrl.StrokeVectorEnv(num_envs=n), n, steps)
        sync = gymnasium.vector.SyncVectorEnv([lambda: icrl.StrokeEnv() for _ in range(n)])
        theirs = rate(sync, n, steps if n <= 64 else 50)
        print(f"N = {n:5d}: StrokeVectorEnv {ours:12,.0f} steps/s   SyncVectorEnv {theirs:10,.0f} steps/s   {ours / theirs:6.1f}x")


if __name__ == "__main__":
    main()
