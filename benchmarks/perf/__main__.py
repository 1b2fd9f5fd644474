"""``make perf``: every speed benchmark of the project, one after the other, in one process.

Each module in this package with a ``main()`` prints its own table; the figures are per this
machine and are quoted with the command that produced them.
"""

from __future__ import annotations

import importlib
import sys
import time

MODULES = ["env_perf", "goal_perf", "data_perf", "collect_perf", "baselines_perf", "mosdt_perf"]


def main() -> None:
    only = sys.argv[1:]
    unknown = [name for name in only if name not in MODULES]
    if unknown:
        hint = ("gpu_perf is left out of `make perf` (it is sized for a GPU): run "
                "`python -m benchmarks.perf.gpu_perf --device cuda`" if "gpu_perf" in unknown else
                "module options: `python -m benchmarks.perf.<module> --help`")
        sys.exit(f"unknown benchmark module(s) {', '.join(unknown)}; valid: {', '.join(MODULES)}. {hint}")
    for name in MODULES:
        if only and name not in only:
            continue
        try:
            module = importlib.import_module(f"benchmarks.perf.{name}")
        except ModuleNotFoundError as error:
            if error.name != f"benchmarks.perf.{name}":
                raise
            continue
        print(f"\n== {name} ==", flush=True)
        start = time.perf_counter()
        module.main([])
        print(f"({name}: {time.perf_counter() - start:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
