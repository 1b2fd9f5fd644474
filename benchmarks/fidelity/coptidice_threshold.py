"""COptiDICE's cost threshold, OSRL's against kappa / T: what the multiplier does on real data.

    python -m benchmarks.fidelity.coptidice_threshold "$MOSDB_HOME/build/lite/9l8Humanoid/mappo-lag-200/seed0/shards/*.h5"

Trains COptiDICE for ``--steps`` updates per threshold (cost limit 25, seed 0, 1 thread) and prints
how often lambda fell, its first and last value, and the weighted cost it was compared with. The
figures in ``baselines/coptidice.py``'s docstring came from this on the shards named above.
"""

from __future__ import annotations

import argparse
import glob

import numpy as np
import torch

from baselines.coptidice import COST_THRESHOLDS, COptiDICE, COptiDICEConfig
from mosdb.data import open_dataset


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("shards", help="a glob of shard files")
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    ds = open_dataset(sorted(glob.glob(args.shards)))
    print(f"{len(ds)} episodes, mean cost {ds.episode_cost_returns().mean():.1f}")
    torch.set_num_threads(1)
    for threshold in COST_THRESHOLDS:
        torch.manual_seed(args.seed)
        algo = COptiDICE(COptiDICEConfig(cost_limit=25.0, cost_threshold=threshold, seed=args.seed), ds.spec, ds)
        rng = np.random.default_rng(args.seed)
        stats = [algo.update(algo.sample(rng)) for _ in range(args.steps)]
        lam = np.array([s["lmbda"] for s in stats])
        cost = np.array([s["weighted_cost"] for s in stats])
        print(f"{threshold:9s} qc_thres {algo.qc_thres:.4f}: lambda {lam[0]:.3f} -> {lam[-1]:.3f}, fell on "
              f"{int((np.diff(lam) < 0).sum())} of {len(lam) - 1} steps; weighted cost mean {cost.mean():.3f}, "
              f"max {cost.max():.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
