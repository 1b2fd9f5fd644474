"""ms per training step of CDT and MOSDT on a device, at batch 64 and 2048, beside the paper's Table 5.

    python -m benchmarks.perf.gpu_perf --device cuda            # sized for a few minutes on a GPU (not yet run on one)
    python -m benchmarks.perf.gpu_perf --device cpu --steps 3   # the same code path on the CPU

Data: a real shard per task (``build_demo_shard``: the scripted policy in the MuJoCo env). Batches are
drawn beforehand by each algorithm's own sampler and moved to the device, so a timed step is one
``update`` (forward, losses, backward, AdamW, temperature step), fp32 and, with ``--bf16``, also under
bfloat16 autocast. Each configuration runs ``--warmup`` untimed steps, then ``--steps`` timed ones
(wall time, the device synchronized around each step); the median is printed. The paper (Table 5,
RTX 4090D, batch 64): CDT 6.1 ms and MOSDT 11.3 ms on 2x3HalfCheetah, 6.3 and 26.4 ms on 6x1HalfCheetah.
Tasks: 2x3HalfCheetah and 6x1HalfCheetah (``--tasks``). Results print as a table and, with ``--json
FILE``, as JSON.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import torch

from baselines.cdt import CDT, CDTConfig
from mosdb.data import build_demo_shard, open_dataset
from mosdb.envs import get_task
from mosdb.offline.device import place, resolve_device, to_device
from mosdt.algorithm import MOSDTAlgorithm
from mosdt.config import MOSDTConfig

PAPER_MS = {("cdt", "2x3HalfCheetah"): 6.1, ("mosdt", "2x3HalfCheetah"): 11.3,
            ("cdt", "6x1HalfCheetah"): 6.3, ("mosdt", "6x1HalfCheetah"): 26.4}
"""Table 5 of the paper (RTX 4090D, batch 64)."""


def _build(algo: str, task: str, dataset, batch_size: int):
    spec = get_task(task)
    if algo == "cdt":
        return CDT(replace(CDTConfig(), batch_size=batch_size), spec, dataset)
    return MOSDTAlgorithm(replace(MOSDTConfig(task=task), batch_size=batch_size), spec, dataset)


def time_steps(algo, device, steps: int, warmup: int, bf16: bool, seed: int = 0) -> list[float]:
    """Wall ms of ``steps`` updates after ``warmup`` untimed ones, batches drawn beforehand."""
    import numpy as np

    rng = np.random.default_rng(seed)
    batches = [to_device(algo.sample(rng), device) for _ in range(warmup + steps)]
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    times = []
    for k, batch in enumerate(batches):
        sync()
        start = time.perf_counter()
        with torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=bf16):
            algo.update(batch)
        sync()
        if k >= warmup:
            times.append((time.perf_counter() - start) * 1000)
    return times


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="auto")
    parser.add_argument("--tasks", default="2x3HalfCheetah,6x1HalfCheetah")
    parser.add_argument("--batches", default="64,2048")
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--bf16", action="store_true", help="also time every configuration under bf16 autocast")
    parser.add_argument("--episodes", type=int, default=4, help="episodes of the demo shard per task")
    parser.add_argument("--json", dest="json_path", default=None)
    args = parser.parse_args(argv)
    device = resolve_device(args.device)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU"
    print(f"device {device} ({name}), torch {torch.__version__}, {args.steps} timed steps after {args.warmup}")
    print(f"{'task':<16}{'algo':<7}{'batch':>6}{'precision':>10}{'ms/step':>10}{'paper (4090D, b64)':>20}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for task in args.tasks.split(","):
            shard = build_demo_shard(Path(tmp) / f"{task}.h5", task=task, episodes=args.episodes, seed=0)
            dataset = open_dataset(shard)
            for batch_size in (int(b) for b in args.batches.split(",")):
                for algo_name in ("cdt", "mosdt"):
                    for bf16 in ((False, True) if args.bf16 else (False,)):
                        torch.manual_seed(0)
                        algo = _build(algo_name, task, dataset, batch_size)
                        place(algo, str(device))
                        ms = statistics.median(time_steps(algo, device, args.steps, args.warmup, bf16))
                        paper = PAPER_MS.get((algo_name, task)) if batch_size == 64 else None
                        row = {"task": task, "algo": algo_name, "batch": batch_size,
                               "precision": "bf16" if bf16 else "fp32", "ms_per_step": round(ms, 2),
                               "paper_ms": paper, "device": str(device), "device_name": name}
                        rows.append(row)
                        print(f"{task:<16}{algo_name:<7}{batch_size:>6}{row['precision']:>10}{ms:>10.2f}"
                              f"{'' if paper is None else f'{paper:.1f}':>20}", flush=True)
    if args.json_path:
        Path(args.json_path).write_text(json.dumps(rows, indent=2) + "\n")
    return rows


if __name__ == "__main__":
    main()
