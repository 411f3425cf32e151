"""Python-side cost of slk.Model against the same model written by hand in numpy.

    python crates/slk-py/bench/predict.py   (after `pip install ./crates/slk-py`)

Prints the median of repeated timings for one state and for a batch of 10^5 states: the
latent step `predict(z, u)` and the whole `predict_state(x, u)` (encode, step, decode).
"""

import statistics
import time
from pathlib import Path

import numpy as np

import slk

MODEL = Path(__file__).resolve().parents[2] / "slk-core" / "models" / "sensor_d2.slk"


def numpy_model(m: slk.Model):
    w = m.weights()
    ka, kb = m.koopman()
    mean, std = w["x_mean"], w["x_std"]

    def encode(x):
        h = np.maximum((x - mean) / std @ w["encoder.w1"] + w["encoder.b1"], 0.0)
        return 1.0 / (1.0 + np.exp(-(h @ w["encoder.w2"] + w["encoder.b2"])))

    def decode(z):
        h = np.maximum(z @ w["decoder.w1"] + w["decoder.b1"], 0.0)
        return (h @ w["decoder.w2"] + w["decoder.b2"]) * std + mean

    def predict(z, u):
        return z @ ka.T + u @ kb.T

    return encode, decode, predict


def median_time(f, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    m = slk.Model.load(MODEL)
    encode, decode, predict = numpy_model(m)
    rng = np.random.default_rng(0)
    for n, repeat in ((1, 20000), (100_000, 20)):
        x = rng.normal(scale=0.3, size=(n, 4)) if n > 1 else rng.normal(scale=0.3, size=4)
        u = rng.normal(size=(n, 1)) if n > 1 else rng.normal(size=1)
        z = m.encode(x)
        # The hand-written model agrees to float32 precision.
        assert np.allclose(decode(predict(encode(x), u)), m.predict_state(x, u), atol=1e-4)
        rows = [
            ("slk predict(z, u)", lambda: m.predict(z, u)),
            ("numpy predict(z, u)", lambda: predict(z, u)),
            ("slk predict_state(x, u)", lambda: m.predict_state(x, u)),
            ("numpy encode+predict+decode", lambda: decode(predict(encode(x), u))),
        ]
        for name, f in rows:
            t = median_time(f, repeat)
            print(f"n = {n:>6}  {name:<30} {t * 1e6:10.2f} µs  ({t / n * 1e9:8.1f} ns per state)")


if __name__ == "__main__":
    main()
