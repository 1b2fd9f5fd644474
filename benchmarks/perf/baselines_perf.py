"""Training steps/s of every baseline at batch 64 on 2x3HalfCheetah data, and CDT against OSRL's step.

Each algorithm is built with its default (OSRL) config on a demo shard of the task (full-length
scripted episodes), batches are drawn beforehand, and single ``update`` calls are timed (median after
a warm-up). CDT is also timed against a re-creation of OSRL's ``CDTTrainer.train_one_step`` on the
same model and batches (``nn.MultiheadAttention`` with causal and key-padding masks, ``nn.Dropout``,
``torch.distributions.Normal`` with boolean-mask means, the cost-accuracy and zero-weight state-loss
terms, default AdamW and grad clipping, ``LambdaLR``, the ``.item()`` calls), in interleaved rounds
alternating step by step so that load on the machine hits both alike (wall and CPU time). Target
(speed issue): CDT step <= 0.4x OSRL's. ``--bf16`` adds a third contender, our CDT step under CPU
bfloat16 autocast (``bench --bf16``; AMX/AVX-512-BF16 matmuls where the CPU has them), with the
largest relative difference of its losses from the fp32 step on the same batches and weights.

    python -m benchmarks.perf.baselines_perf [--steps 30] [--threads 2] [--algos cdt ...] [--bf16] [--json out.json]

On a machine other jobs share, set OMP_WAIT_POLICY=PASSIVE (before Python starts): with spinning
OpenMP threads and a busy core, a 2-thread step can take 10-100x longer, for both contenders.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from baselines.cdt import CDT
from baselines.registry import ALGORITHMS, get_algorithm
from mosdb.data import build_demo_shard, open_dataset
from mosdb.envs import get_task
from mosdb.offline.loop import keep_freed_memory


class OSRLReferenceStep:
    """OSRL's CDT train_one_step, re-created on our CDT model (same weights, same batches)."""

    def __init__(self, algo: CDT):
        self.model, self.c = algo.model, algo.config
        self.log_temperature = algo.log_temperature.detach().clone().requires_grad_(True)
        self.optim = torch.optim.AdamW(self.model.parameters(), lr=self.c.learning_rate,
                                       betas=(self.c.beta1, self.c.beta2), weight_decay=self.c.weight_decay)
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(
            self.optim, lambda steps: min((steps + 1) / self.c.lr_warmup_steps, 1))
        self.temperature_optim = torch.optim.Adam([self.log_temperature], lr=1e-4, betas=[0.9, 0.999])
        self.target_entropy = -float(algo.model.mu.out_features)

    def __call__(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        mask = b["mask"].double()  # OSRL's collate yields a float64 mask
        padding_mask = ~mask.to(torch.bool)
        mu, log_std, cost_logp, state_preds = self.model.reference_forward(
            b["observations"], b["actions"], b["returns_to_go"], b["costs_to_go"], b["timesteps"], padding_mask)
        dist = torch.distributions.Normal(mu, log_std.exp())
        log_likelihood = dist.log_prob(b["actions"])[mask > 0].mean()
        entropy = dist.entropy()[mask > 0].mean()
        temperature = self.log_temperature.exp().detach()
        act_loss = -(log_likelihood + temperature * entropy)
        cost_logp = cost_logp.reshape(-1, 2)
        costs = b["costs"].flatten().long().detach()
        cost_loss = (F.nll_loss(cost_logp, costs, reduction="none") * mask.flatten()).mean()
        pred = cost_logp.data.max(dim=1)[1]
        acc = (pred.eq(costs.data.view_as(pred)) * mask.flatten()).sum() / mask.sum()
        state_loss = (F.mse_loss(state_preds[:, :-1], b["observations"][:, 1:].detach(), reduction="none")
                      * mask[:, :-1].unsqueeze(-1)).mean()
        loss = act_loss + self.c.loss_cost_weight * cost_loss + self.c.loss_state_weight * state_loss
        self.optim.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.c.clip_grad)
        self.optim.step()
        self.temperature_optim.zero_grad()
        (self.log_temperature.exp() * (entropy - self.target_entropy).detach()).backward()
        self.temperature_optim.step()
        self.scheduler.step()
        return {"loss": loss.item(), "nll": -log_likelihood.item(), "ent": entropy.item(), "acc": acc.item(),
                "state_loss": state_loss.item(), "lr": self.scheduler.get_last_lr()[0]}


def _time(step, batches) -> tuple[list[float], list[float]]:
    """Wall and CPU (this process) seconds of ``step`` on each batch."""
    wall, cpu = [], []
    for batch in batches:
        t, c = time.perf_counter(), time.process_time()
        step(batch)
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return wall, cpu


def _interleaved(steps: dict, batches) -> dict[str, tuple[list[float], list[float]]]:
    """Time several step functions on the same batches, alternating step by step."""
    out = {name: ([], []) for name in steps}
    for batch in batches:
        for name, step in steps.items():
            wall, cpu = _time(step, [batch])
            out[name][0].extend(wall)
            out[name][1].extend(cpu)
    return out


def _bf16_step(algo: CDT):
    """Our CDT ``update`` under CPU bfloat16 autocast, on a copy of the algorithm (its own weights and
    optimizer)."""
    algo = copy.deepcopy(algo)

    def step(batch: dict[str, torch.Tensor]) -> dict[str, float]:
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return algo.update(batch)
    return step


def _bf16_loss_gap(algo: CDT, batches) -> float:
    """Largest relative gap between the losses of fp32 and bf16 training from the same weights on the
    same batches, torch's generator reseeded alike before each step (bf16 dropout masks read 16-bit
    draws of it, fp32 ones 32-bit draws, so the masks differ)."""
    fp32, bf16 = copy.deepcopy(algo), _bf16_step(algo)
    gap = 0.0
    for k, batch in enumerate(batches):
        torch.manual_seed(k)
        a = fp32.update(batch)["loss"]
        torch.manual_seed(k)
        gap = max(gap, abs(bf16(batch)["loss"] - a) / abs(a))
    return gap


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="2x3HalfCheetah")
    parser.add_argument("--episodes", type=int, default=6, help="full-length demo episodes in the shard")
    parser.add_argument("--steps", type=int, default=30, help="timed updates per algorithm")
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--algos", nargs="*", default=list(ALGORITHMS))
    parser.add_argument("--bf16", action="store_true", help="also time our CDT step under bfloat16 autocast")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    keep_freed_memory()  # as mosdb.offline.train does (both steps below run in this process)
    spec = get_task(args.task)
    load_before = os.getloadavg()[0]
    results: dict = {"task": spec.name, "batch_size": 64, "threads": args.threads, "torch": torch.__version__,
                     "algorithms": {}}
    with tempfile.TemporaryDirectory() as tmp:
        shard = build_demo_shard(Path(tmp) / "data.h5", task=spec.name, episodes=args.episodes, seed=0,
                                 max_steps=None)
        dataset = open_dataset(shard)
        print(f"{spec.name}: {dataset.num_steps} steps, batch 64, {args.threads} threads, torch {torch.__version__}")
        print(f"{'algorithm':<11}{'ms/step':>10}{'steps/s':>10}{'sample ms':>11}")
        for name in args.algos:
            torch.manual_seed(0)
            cls = get_algorithm(name)
            algo = cls(cls.config_class(), spec, dataset)
            rng = np.random.default_rng(0)
            n = args.warmup + args.steps
            t = time.perf_counter()
            batches = [algo.sample(rng) for _ in range(n)]
            sample_ms = 1e3 * (time.perf_counter() - t) / n
            if name == "cdt":
                reference = OSRLReferenceStep(copy.deepcopy(algo))
                steps = {"ours": algo.update, "osrl": reference}
                if args.bf16:
                    gap = _bf16_loss_gap(algo, batches)
                    steps["bf16"] = _bf16_step(algo)
                _interleaved(steps, batches[: args.warmup])
                timed = _interleaved(steps, batches[args.warmup:])
                (ours, ours_cpu), (osrl, osrl_cpu) = timed["ours"], timed["osrl"]
                med, ref_med = statistics.median(ours), statistics.median(osrl)
                cpu, ref_cpu = statistics.median(ours_cpu), statistics.median(osrl_cpu)
                results["cdt_vs_osrl"] = {"ours_ms": 1e3 * med, "osrl_ms": 1e3 * ref_med, "ratio": med / ref_med,
                                          "ours_cpu_ms": 1e3 * cpu, "osrl_cpu_ms": 1e3 * ref_cpu,
                                          "cpu_ratio": cpu / ref_cpu, "target_ratio": 0.4, "steps_timed": len(ours)}
                if args.bf16:
                    wall, cpu_times = timed["bf16"]
                    results["cdt_vs_osrl"].update(
                        bf16_ms=1e3 * statistics.median(wall), bf16_ratio=statistics.median(wall) / ref_med,
                        bf16_cpu_ratio=statistics.median(cpu_times) / ref_cpu, bf16_max_relative_loss_gap=gap,
                        bf16_gap_steps=len(batches))
            else:
                times = _time(algo.update, batches)[0][args.warmup:]
                med = statistics.median(times)
            results["algorithms"][name] = {"ms_per_step": 1e3 * med, "steps_per_s": 1.0 / med, "sample_ms": sample_ms}
            print(f"{name:<11}{1e3 * med:>10.1f}{1.0 / med:>10.1f}{sample_ms:>11.2f}")
    if "cdt_vs_osrl" in results:
        r = results["cdt_vs_osrl"]
        print(f"CDT step {r['ours_ms']:.1f} ms vs OSRL's {r['osrl_ms']:.1f} ms: {r['ratio']:.2f}x wall, "
              f"{r['ours_cpu_ms']:.1f} vs {r['osrl_cpu_ms']:.1f} ms CPU: {r['cpu_ratio']:.2f}x "
              f"(target <= 0.4x; medians of {r['steps_timed']} steps each, alternating)")
        if "bf16_ms" in r:
            print(f"CDT step under bf16 autocast {r['bf16_ms']:.1f} ms: {r['bf16_ratio']:.2f}x OSRL's wall, "
                  f"{r['bf16_cpu_ratio']:.2f}x CPU; its losses differ from fp32's by up to "
                  f"{100 * r['bf16_max_relative_loss_gap']:.2f}% over {r['bf16_gap_steps']} steps (same weights, batches, generator seeds)")
    results["load_average"] = [load_before, os.getloadavg()[0]]
    print(f"1-min load average before/after: {load_before:.2f} / {os.getloadavg()[0]:.2f}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return results


if __name__ == "__main__":
    main()
