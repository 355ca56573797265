"""Run the benchmarks: ``python -m bench [NAME ...]`` (``make bench`` runs them all).

Each ``bench/bench_NAME.py`` has a ``main()`` that prints its figures, each with the
target it is held to and, where it applies, a ratio against a reference measured in
the same run (so a shared, noisy machine shows in both numbers alike). Timings belong
here, never in the unit tests.
"""

from __future__ import annotations

import importlib
import sys
import time
import traceback
from pathlib import Path


def discover() -> list[str]:
    """Names of the benchmarks, ``bench_NAME.py`` -> ``NAME``, sorted."""
    here = Path(__file__).parent
    return sorted(p.stem[len("bench_"):] for p in here.glob("bench_*.py"))


def main(argv: list[str]) -> int:
    names = argv or discover()
    unknown = sorted(set(names) - set(discover()))
    if unknown:
        print(f"unknown benchmark(s): {', '.join(unknown)}; have: {', '.join(discover())}")
        return 2
    failed: list[str] = []
    for name in names:
        print(f"\n=== bench {name} ===", flush=True)
        start = time.perf_counter()
        try:
            module = importlib.import_module(f"bench.bench_{name}")
            module.main()
        except Exception:
            traceback.print_exc()
            failed.append(name)
        print(f"--- {name}: {time.perf_counter() - start:.1f} s", flush=True)
    if failed:
        print(f"\nbenchmarks that crashed: {', '.join(failed)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
