"""Training sequences per second through icrl.data (the Rust builder behind
numpy arrays), one thread: the tiny preset's [data] section (S = 32, H = 50,
K = 2, synthetic glyphs, N = all), batch 32, median of 3 rounds of 100
batches. The Rust builder's own rate: cargo bench --profile dev -p icrl-env
--bench sequences (same host, same run).

    python bench/data_rate.py
"""

import statistics
import time

import icrl


def main():
    rates = []
    for r in range(3):
        stream = icrl.data.sequences({"batch_size": 32}, seed=r)
        next(stream)
        t0 = time.perf_counter()
        for _ in range(100):
            next(stream)
        rates.append(100 * 32 / (time.perf_counter() - t0))
    print(f"icrl.data: {statistics.median(rates):,.0f} sequences/s (rounds {', '.join(f'{v:,.0f}' for v in rates)})")


if __name__ == "__main__":
    main()
