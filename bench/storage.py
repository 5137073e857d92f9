"""Time to store one 1,000-sample run and to load a profile of 50 such runs.

    python bench/storage.py [--repeats 30] [--samples 1000] [--runs 50]

Targets (issue 4): store <= 5 ms, load <= 50 ms. "Store" is ``ProfileStore.add_run`` of a
unicycle run (1,000 states ``(x, y, heading)`` and controls ``(v, omega)``), committed with
``synchronous=FULL`` (the default), so the figure includes the fsync, whose cost depends on the
disk and on what else writes to it; ``power_safe=False`` (``NORMAL``) is timed beside it. "Load" is ``ProfileStore.dataset()``: every
run's samples decoded and validated into a ``casl.Dataset`` with labels from the ranking rule, and,
for comparison, ``runs()`` (metadata only). Medians over the repeats, on a fresh database in a
temporary folder.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from casl.storage import Store


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def _store_ms(path: Path, pair, repeats: int, power_safe: bool) -> float:
    with Store(path, power_safe=power_safe) as store:
        profile = store.open_profile(store.create_profile("bench-store").name)
        return _median_ms(
            lambda: profile.add_run(pair, outcome="goal", dt=0.02, clearance=0.4, assist=True),
            repeats,
        )


def main(repeats: int = 30, samples: int = 1000, runs: int = 50) -> None:
    rng = np.random.default_rng(0)
    pair = (rng.normal(size=(samples, 3)), rng.normal(size=(samples, 2)))
    with tempfile.TemporaryDirectory() as tmp:
        full_ms = _store_ms(Path(tmp) / "full.db", pair, repeats, power_safe=True)
        normal_ms = _store_ms(Path(tmp) / "normal.db", pair, repeats, power_safe=False)
        with Store(Path(tmp) / "load.db") as store:
            load_profile = store.open_profile(store.create_profile("bench-load").name)
            session = load_profile.start_session("corridor")
            for i in range(runs):
                load_profile.add_run(
                    (rng.normal(size=(samples, 3)), rng.normal(size=(samples, 2))),
                    outcome="collision" if i % 4 == 0 else "goal",
                    dt=0.02,
                    session_id=session,
                    clearance=float(rng.random()),
                )
            load_ms = _median_ms(load_profile.dataset, repeats)
            list_ms = _median_ms(load_profile.runs, repeats)
            n = sum(len(d) for d in load_profile.dataset().demonstrations)
    print(
        f"store one {samples}-sample run (synchronous=FULL, the default): {full_ms:7.2f} ms  (target <= 5 ms)"
    )
    print(f"store one {samples}-sample run (power_safe=False, NORMAL):      {normal_ms:7.2f} ms")
    print(
        f"load a profile of {runs} runs as a Dataset ({n} samples):  {load_ms:7.2f} ms  (target <= 50 ms)"
    )
    print(f"list those {runs} runs (no samples):                        {list_ms:7.2f} ms")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--runs", type=int, default=50)
    args = parser.parse_args()
    main(args.repeats, args.samples, args.runs)
