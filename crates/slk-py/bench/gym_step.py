"""Time per plant-step of the slk Gymnasium environments against gymnasium's own CartPole-v1,
measured in the same run.

    python crates/slk-py/bench/gym_step.py   (after `pip install "./crates/slk-py[gym]"`)

Prints the median over repeats of: one `step` of the single environment (slk's
CartPoleLink-v0 at 15 dB with the link in the loop, and CartPole-v1), and one `step` of a
vector of N environments divided by N (slk's vector entry point, one Rust call; gymnasium's
numpy CartPoleVectorEnv), with zero actions so no episode ends in the timed window.
"""

import statistics
import time

import gymnasium
import numpy as np

import slk.gym

REPEATS, STEPS = 7, 200


def per_step(step, n: int) -> float:
    times = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        step()
        times.append((time.perf_counter() - t) / n)
    return statistics.median(times)


def main() -> None:
    rows = []
    slk_env = slk.gym.CartPoleLinkEnv(system=1, snr_db=15.0)
    a = np.zeros(1)

    def slk_one() -> None:
        slk_env.reset(seed=0)
        for _ in range(STEPS):
            slk_env.step(a)

    gym_env = gymnasium.make("CartPole-v1").unwrapped

    def gym_one() -> None:
        gym_env.reset(seed=0)
        for _ in range(STEPS):
            gym_env.step(1)  # ends after ~10 steps; CartPole-v1 keeps stepping (with a warning off)

    gymnasium.logger.min_level = 40
    rows.append(("single env: slk CartPoleLink-v0", per_step(slk_one, STEPS)))
    rows.append(("single env: gymnasium CartPole-v1", per_step(gym_one, STEPS)))
    for n in (100, 1000, 10000):
        v = gymnasium.make_vec(slk.gym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point")
        g = gymnasium.make_vec("CartPole-v1", num_envs=n, vectorization_mode="vector_entry_point")
        za, ga = np.zeros((n, 1)), np.ones(n, dtype=np.int64)

        def slk_vec() -> None:
            v.reset(seed=0)
            for _ in range(STEPS):
                v.step(za)

        def gym_vec() -> None:
            g.reset(seed=0)
            for _ in range(STEPS):
                g.step(ga)

        rows.append((f"vector of {n}: slk (one Rust call a step)", per_step(slk_vec, STEPS * n)))
        rows.append((f"vector of {n}: gymnasium CartPoleVectorEnv (numpy)", per_step(gym_vec, STEPS * n)))
    for name, s in rows:
        print(f"{name:55s} {s * 1e9:10.0f} ns / plant-step")


if __name__ == "__main__":
    main()
