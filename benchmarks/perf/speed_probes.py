"""Where the time of a training step, a rollout and an update goes: the figures behind the speed
issue's analysis (README "Speed"), each remade by one section of this script.

- ``cdt``: a CDT train step on 2x4Ant data (batch 64): its FLOPs (torch's FlopCounterMode), and
  torch.profiler's self CPU time per step grouped into matmuls, GELU, dropout masks, softmax,
  LayerNorm, optimizer, casts/copies and the rest; in fp32 and under bf16 autocast.
- ``rollout``: CPU seconds per 1,000 vector steps (10 envs) of each part of the collector's rollout
  on 2x3HalfCheetah (actor forward, env step, recorder, shard writer), beside raw stepping.
- ``update``: the share of one MAPPO-L update spent in the critics, a critic step's parts at 1,000
  rows, and ns per element of ELU and LayerNorm at that size.
- ``writer``: ms to write one 1,000-step episode, gzip on and off.

Times are CPU seconds of this process, 1 torch thread; they are of the machine they run on.

    python -m benchmarks.perf.speed_probes [--sections cdt,rollout,update,writer]
"""

from __future__ import annotations

import argparse
import functools
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

CATEGORIES = {
    "matmul": ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm"),
    "gelu": ("aten::gelu", "aten::gelu_backward"),
    "dropout masks": ("aten::random_", "aten::ge"),
    "softmax": ("aten::_softmax", "aten::_softmax_backward_data"),
    "layer norm": ("aten::native_layer_norm", "aten::native_layer_norm_backward"),
    "copies and casts": ("aten::copy_",),
}


def _cdt(steps: int) -> None:
    from torch.profiler import ProfilerActivity, profile
    from torch.utils.flop_counter import FlopCounterMode

    from baselines.cdt import CDT, CDTConfig
    from mosdb.data import build_demo_shard, open_dataset
    from mosdb.envs import get_task
    from mosdb.offline.loop import keep_freed_memory

    keep_freed_memory()
    with tempfile.TemporaryDirectory() as tmp:
        dataset = open_dataset(build_demo_shard(Path(tmp) / "d.h5", "2x4Ant", episodes=3, seed=0, max_steps=None))
        algo = CDT(CDTConfig(), get_task("2x4Ant"), dataset)
    rng = np.random.default_rng(0)
    batches = [algo.sample(rng) for _ in range(steps + 5)]
    with FlopCounterMode(display=False) as flops:
        algo.update(batches[0])
    print(f"CDT step, 2x4Ant, batch 64: {flops.get_total_flops() / 1e9:.2f} GFLOP")
    for precision in ("fp32", "bf16"):
        autocast = functools.partial(torch.autocast, "cpu", dtype=torch.bfloat16, enabled=precision == "bf16")
        with autocast():
            for batch in batches[:5]:
                algo.update(batch)
        start = time.process_time()
        with autocast():
            for batch in batches[5:]:
                algo.update(batch)
        plain_ms = 1e3 * (time.process_time() - start) / steps
        with profile(activities=[ProfilerActivity.CPU]) as prof, autocast():
            for batch in batches[5:]:
                algo.update(batch)
        self_ms = {e.key: e.self_cpu_time_total / 1e3 / steps for e in prof.key_averages()}
        total = sum(self_ms.values())
        parts = {name: sum(self_ms.get(op, 0.0) for op in ops) for name, ops in CATEGORIES.items()}
        parts["optimizer"] = sum(v for k, v in self_ms.items() if k.startswith(("Optimizer.", "aten::_foreach")))
        parts["rest"] = total - sum(parts.values())
        print(f"  {precision}: {plain_ms:.1f} ms/step unprofiled; profiled {total:.1f} ms/step of self time: "
              + ", ".join(f"{name} {ms:.1f}" for name, ms in parts.items()))


def _rollout(repeats: int) -> None:
    from benchmarks.perf.collect_perf import _Raw, _Rollout
    from mosdb.envs import get_task

    with tempfile.TemporaryDirectory() as tmp:
        rollout = _Rollout("2x3HalfCheetah", "mappo-lag", 10, 1000, Path(tmp))
        raw = _Raw(get_task("2x3HalfCheetah"), 10, "policy")
        rollout.run(1000)
        spent: dict[str, float] = {}

        def timed(label, fn):
            @functools.wraps(fn)
            def wrapper(*args, **kwargs):
                start = time.process_time()
                try:
                    return fn(*args, **kwargs)
                finally:
                    spent[label] = spent.get(label, 0.0) + time.process_time() - start
            return wrapper

        rollout.actors.act = timed("actor forward", rollout.actors.act)
        rollout.env.step = timed("env step", rollout.env.step)
        rollout.recorder.record = timed("recorder", rollout.recorder.record)
        rollout.writer.add = timed("shard writer", rollout.writer.add)
        raw.env.step = timed("raw env step", raw.env.step)
        for _ in range(repeats):
            timed("rollout total", rollout.run)(1000)
            timed("raw total", raw.run)(1000)
        rollout.writer.close()
    print("rollout, 2x3HalfCheetah, CPU s per 1,000 vector steps of 10 envs: "
          + ", ".join(f"{k} {v / repeats:.3f}" for k, v in spent.items()))


def _update() -> None:
    import torch.nn.functional as F

    from benchmarks.perf.collect_perf import _Rollout
    from collectors.base import SequentialAgents, huber
    from collectors.networks import Critic
    from collectors.runner import make_algorithm
    from collectors.sweep import algo_config

    with tempfile.TemporaryDirectory() as tmp:
        probe = _Rollout("2x3HalfCheetah", "mappo-lag", 10, 1000, Path(tmp))
        probe.run(1000)
        probe.writer.close()
    algo = make_algorithm(probe.collector.run, algo_config("mappo-lag"), probe.collector.spec)
    critic_s = 0.0
    original = SequentialAgents.critic_step

    def critic_step(self, *args):
        nonlocal critic_s
        start = time.process_time()
        try:
            return original(self, *args)
        finally:
            critic_s += time.process_time() - start
    algo.critic_step = critic_step.__get__(algo)
    start = time.process_time()
    algo.update(probe.rollout)
    total = time.process_time() - start
    print(f"MAPPO-L update, 2x3HalfCheetah, 10,000 env steps: {total:.2f} CPU s, critics {100 * critic_s / total:.0f}%")

    state_dim, rows = probe.collector.spec.state_dim, 1000
    critic = Critic(state_dim, 128, 2)
    optim = torch.optim.Adam(critic.parameters(), lr=5e-4, eps=1e-5)
    x, y = torch.randn(rows, state_dim), torch.randn(rows)
    parts: dict[str, float] = {}
    for k in range(220):
        marks = [time.process_time()]
        values = critic(x)
        marks.append(time.process_time())
        loss = huber(y - values, 10.0).mean()
        optim.zero_grad()
        loss.backward()
        marks.append(time.process_time())
        torch.nn.utils.clip_grad_norm_(critic.parameters(), 10.0)
        marks.append(time.process_time())
        optim.step()
        marks.append(time.process_time())
        if k >= 20:
            for name, a, b in zip(("forward", "loss+backward", "clip", "adam"), marks, marks[1:], strict=False):
                parts[name] = parts.get(name, 0.0) + (b - a) / 200
    print(f"critic step at {rows} rows, ms: " + ", ".join(f"{k} {1e3 * v:.2f}" for k, v in parts.items()))
    h = torch.randn(rows, 128)
    for name, fn in (("ELU", lambda: F.elu(h)), ("LayerNorm", lambda: F.layer_norm(h, (128,)))):
        for _ in range(20):
            fn()
        start = time.process_time()
        for _ in range(500):
            fn()
        print(f"  {name} on ({rows}, 128): {1e9 * (time.process_time() - start) / 500 / h.numel():.2f} ns per element")


def _writer() -> None:
    from mosdb.data import ShardWriter, build_demo_shard, open_dataset
    from mosdb.data.schema import CollectorInfo
    from mosdb.envs import get_task

    spec = get_task("2x3HalfCheetah")
    with tempfile.TemporaryDirectory() as tmp:
        episode = open_dataset(build_demo_shard(Path(tmp) / "d.h5", spec.name, episodes=1, seed=0,
                                                max_steps=None)).episode(0)
        for compress in (True, False):
            with ShardWriter(Path(tmp) / f"w{compress}.h5", spec, CollectorInfo("random", 25.0, 0),
                             compress=compress) as writer:
                start = time.process_time()
                for _ in range(20):
                    writer.add(episode)
                ms = 1e3 * (time.process_time() - start) / 20
            print(f"shard writer, one {episode.length}-step episode, gzip {'on' if compress else 'off'}: {ms:.2f} ms")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sections", default="cdt,rollout,update,writer")
    parser.add_argument("--steps", type=int, default=10, help="CDT steps timed and profiled")
    parser.add_argument("--repeats", type=int, default=3, help="rollouts of 1,000 vector steps timed")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    sections = {"cdt": lambda: _cdt(args.steps), "rollout": lambda: _rollout(args.repeats), "update": _update,
                "writer": _writer}
    for name in args.sections.split(","):
        if name not in sections:
            parser.error(f"unknown section {name!r}; valid: {', '.join(sections)}")
        sections[name]()


if __name__ == "__main__":
    main()
