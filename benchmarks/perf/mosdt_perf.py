"""MOSDT against CDT, side by side: training-step time at batch 64 and execution latency.

Data: a small real shard per task (``mosdb.data.build_demo_shard``: the scripted policy in the real
environment, full 1000-step episodes); every batch is drawn beforehand by each algorithm's own
sampler, so a timed step is one ``update`` (forward, losses, backward, clip, AdamW, temperature
step), as in the OSRL timing anchor. MOSDT and CDT steps alternate, round by round, so both see
the same machine load. Times are CPU seconds of this process with torch on ``--threads`` threads
(default 1, so other work on a shared machine does not skew the ratios); medians.

Execution: ms per ``act`` call in one environment, with the key/value cache and without it
(recomputing the last K steps, as CDT's rollout), for one agent's own controller
(``policy(agents=[0])``: what runs on each agent in decentralized execution) and for all agents of
the environment in one batched call; CDT's joint ``act`` for comparison. The paper's 4090D figures:
training step MOSDT 11.3 / CDT 6.1 ms (2x3HalfCheetah), 26.4 / 6.3 ms (6x1HalfCheetah); execution
0.54 / 0.75 ms and 0.71 / 0.76 ms. Targets (issue 6): MOSDT step <= 1.0x CDT, and the 6-agent
MOSDT step <= 1.5x the 2-agent one; the speed issue asks <= 2x. The block-work column says why the
latter is out of reach with the paper's layer split: 6x1HalfCheetah runs 6 agents x 2 student layers
where 2x3HalfCheetah runs 2 x 1, about 3.6x the transformer work, and a CPU step follows the work.
``--bf16`` adds the same steps under CPU bfloat16 autocast (``bench --bf16``).

Run: ``python -m benchmarks.perf mosdt_perf`` or ``python -m benchmarks.perf.mosdt_perf [--rounds N]``.
"""

from __future__ import annotations

import argparse
import copy
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from baselines.cdt import CDT, CDTConfig
from mosdb.data import build_demo_shard, open_dataset
from mosdb.envs import get_task
from mosdt.algorithm import MOSDTAlgorithm
from mosdt.config import MOSDTConfig


def _block_tokens(mosdt, cdt) -> tuple[float, float]:
    """Tokens through a transformer block per sample (MOSDT, CDT): what a CPU step's time follows.

    A block's cost is ~12 D^2 multiply-adds per token (qkv 3, output 1, MLP 8); MOSDT's last teacher
    block computes keys and values (2) of every token and the rest (10) for the observation tokens.
    """
    c, n = mosdt.config, mosdt.spec.num_agents
    tokens = c.tokens_per_step * c.seq_len
    student = n * tokens * c.student_layers
    teacher = tokens * (c.teacher_layers - 1) + tokens * (2 + 10 / c.tokens_per_step) / 12
    return student + teacher, 4 * cdt.config.seq_len * cdt.config.num_layers


def _cpu_ms(fn) -> float:
    start = time.process_time()
    fn()
    return (time.process_time() - start) * 1000


def _stats(values: list[float]) -> dict[str, float]:
    return {"best": float(np.min(values)), "median": float(np.median(values))}


def _training(mosdt, cdt, rounds: int, warmup: int, seed: int, bf16: bool = False) -> dict[str, dict[str, float]]:
    """Median and best ms of ``update`` for both; ``bf16``: under CPU bfloat16 autocast (``bench --bf16``)."""
    rng = np.random.default_rng(seed)
    batches = [(mosdt.sample(rng), cdt.sample(rng)) for _ in range(rounds + warmup)]
    times = {"mosdt": [], "cdt": []}

    def update(algo, batch):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            algo.update(batch)
    for r, (bm, bc) in enumerate(batches):
        tm, tc = _cpu_ms(lambda bm=bm: update(mosdt, bm)), _cpu_ms(lambda bc=bc: update(cdt, bc))
        if r >= warmup:
            times["mosdt"].append(tm)
            times["cdt"].append(tc)
    return {name: _stats(values) for name, values in times.items()}


def _execution(mosdt, cdt, dataset, calls: int, warmup: int) -> dict[str, float]:
    """ms per ``act`` of each policy over ``calls`` consecutive steps of one episode; the policies
    take turns call by call, so machine load hits them alike."""
    steps = calls + warmup
    per_agent = dataset.per_agent("state-id")
    obs, rewards = per_agent.observations[:steps], per_agent.rewards[:steps]
    states = dataset.centralized().observations[:steps]
    policies = {}  # name -> (policy, inputs (T, ...), rewards (T, ...))
    for cache in (True, False):
        tag = "cache" if cache else "no_cache"
        policies[f"agent_{tag}"] = (mosdt.policy(use_cache=cache, agents=[0]), obs[:, :1], rewards[:, :1])
        policies[f"all_{tag}"] = (mosdt.policy(use_cache=cache), obs, rewards)
    policies["cdt"] = (cdt.policy(), states, rewards[:, 0])
    times: dict[str, list[float]] = {name: [] for name in policies}
    for policy, _, _ in policies.values():
        policy.reset(1)
    done = np.zeros(1, dtype=bool)
    for t in range(steps):
        for name, (policy, inputs, r) in policies.items():
            x = inputs[t : t + 1]
            ms = _cpu_ms(lambda policy=policy, x=x: policy.act(x))
            policy.observe(r[t : t + 1], np.zeros_like(r[t : t + 1]), done)
            if t >= warmup:
                times[name].append(ms)
    return {name: _stats(values) for name, values in times.items()}


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", default="2x3HalfCheetah,6x1HalfCheetah")
    parser.add_argument("--rounds", type=int, default=20, help="timed training steps per algorithm")
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--calls", type=int, default=200, help="timed act calls per policy")
    parser.add_argument("--episodes", type=int, default=3, help="episodes in each task's demo shard")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--bf16", action="store_true", help="also time both training steps under bfloat16 autocast")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.tasks.split(","):
            spec = get_task(name)
            dataset = open_dataset(build_demo_shard(Path(tmp) / f"{name}.h5", name, episodes=args.episodes,
                                                    seed=args.seed, max_steps=None))
            mosdt = MOSDTAlgorithm(MOSDTConfig(seed=args.seed), spec, dataset)
            cdt = CDT(CDTConfig(seed=args.seed), spec, dataset)
            work_mosdt, work_cdt = _block_tokens(mosdt, cdt)
            row = {"task": name, "agents": spec.num_agents, "work_ratio": work_mosdt / work_cdt,
                   "step": _training(mosdt, cdt, args.rounds, args.warmup, args.seed),
                   "act": _execution(mosdt, cdt, dataset, args.calls, 20)}
            if args.bf16:  # on copies, so the fp32 figures above are of the untouched models
                row["step_bf16"] = _training(copy.deepcopy(mosdt), copy.deepcopy(cdt), args.rounds, args.warmup,
                                             args.seed, bf16=True)
            rows.append(row)
    both = lambda d, f: f"{d['best']:{f}} ({d['median']:{f}})"  # noqa: E731
    print(f"training step, batch 64, ms of CPU time on {args.threads} thread(s): best (median) of {args.rounds}")
    print(f"{'task':<16}{'MOSDT':>16}{'CDT':>16}{'MOSDT/CDT':>14}{'block work MOSDT/CDT':>22}")
    for row in rows:
        m, c = row["step"]["mosdt"], row["step"]["cdt"]
        ratio = {key: m[key] / c[key] for key in m}
        print(f"{row['task']:<16}{both(m, '.1f'):>16}{both(c, '.1f'):>16}{both(ratio, '.2f'):>14}"
              f"{row['work_ratio']:>22.2f}")
        if "step_bf16" in row:
            m, c = row["step_bf16"]["mosdt"], row["step_bf16"]["cdt"]
            print(f"{row['task'] + ' bf16':<16}{both(m, '.1f'):>16}{both(c, '.1f'):>16}"
                  f"{both({key: m[key] / c[key] for key in m}, '.2f'):>14}")
    if len(rows) == 2:
        a, b = rows
        for key in ("step", "step_bf16"):
            if key not in a:
                continue
            scale = {algo: {stat: b[key][algo][stat] / a[key][algo][stat] for stat in ("best", "median")}
                     for algo in ("mosdt", "cdt")}
            print(f"{b['task']} / {a['task']} step{' (bf16)' if key == 'step_bf16' else ''}: "
                  f"MOSDT {both(scale['mosdt'], '.2f')}, CDT {both(scale['cdt'], '.2f')}")
    print(f"\nexecution, ms per act call in one environment: best (median) of {args.calls}")
    names = {"agent_cache": "agent, cache", "agent_no_cache": "agent, no cache", "all_cache": "all, cache",
             "all_no_cache": "all, no cache", "cdt": "CDT joint"}
    print(f"{'task':<16}" + "".join(f"{label:>18}" for label in names.values()))
    for row in rows:
        print(f"{row['task']:<16}" + "".join(f"{both(row['act'][key], '.3f'):>18}" for key in names))
    return rows


if __name__ == "__main__":
    main()
