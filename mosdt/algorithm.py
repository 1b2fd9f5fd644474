"""MOSDT training (Algorithm 1): one gradient step of Eq. (5) on a batch of per-agent windows.

Per step: sample B windows of K steps (CDT's relabelling and cost-weighted sampling), binarize the
cost-to-go (Eq. 7), run every agent's student in one pass, the teacher on the agent-summed student
features (Eq. 2), and minimise sum_i Loss_S^i + Loss_T^i + Loss_D^i. Variants change which terms
are on (see ``MOSDTConfig``); ``kd`` first trains its centralized teacher alone (Eq. 3), then the
students with Eq. (1) + Eq. (4) against the frozen teacher.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import torch
from torch import nn

from mosdb.data import task_layout
from mosdt.config import MOSDTConfig
from mosdt.losses import distillation_loss, relation_loss, supervised_loss, temperature_loss
from mosdt.model import MOSDT
from mosdt.policy import MOSDTPolicy
from mosdt.units import AgentUnits


def model_batch(window: dict[str, np.ndarray], cfg: MOSDTConfig, device="cpu",
                threshold: float | None = None) -> dict[str, torch.Tensor]:
    """Sampler windows (B, K, n, ...) -> the model's layout (B, n, K, ...), scaled, with CBE's B.

    ``costs`` is the safety signal B = [C^i > c^i] of Eq. (7) (``threshold`` c^i, default the limit;
    see :mod:`mosdt.units`), or without CBE the scaled cost-to-go.
    """
    ctg = window["costs_to_go"]
    threshold = cfg.cost_limit if threshold is None else threshold
    cost = (ctg > threshold).astype(np.float32) if cfg.binary_cost else ctg * cfg.cost_scale
    arrays = {"returns": window["returns_to_go"] * cfg.reward_scale, "costs": cost,
              "observations": window["observations"], "actions": window["actions"]}
    out = {key: torch.as_tensor(np.ascontiguousarray(np.swapaxes(value, 1, 2)), dtype=torch.float32,
                                device=device) for key, value in arrays.items()}
    out["timesteps"] = torch.as_tensor(window["timesteps"], dtype=torch.long, device=device)
    out["mask"] = torch.as_tensor(window["mask"], dtype=torch.bool, device=device)
    return out


class MOSDTAlgorithm:
    """MOSDT as an offline algorithm: ``sample(rng)``, ``update(batch)``, ``policy(target_return)``.

    ``obs_dim``: the per-agent observation dim; by default the dataset's per-agent view's, else
    the task's actor observation (state-id).
    """

    name = "mosdt"
    config_class = MOSDTConfig

    def __init__(self, config: MOSDTConfig, spec, dataset=None, obs_dim: int | None = None,
                 device: str | torch.device = "cpu"):
        self.spec, self.device = spec, torch.device(device)
        self.config = cfg = config.resolved(spec.name, spec.episode_len)
        self.max_return = 0.0
        self.units: AgentUnits | None = None
        """Per-agent units from the dataset (mosdt.units); None until a dataset or checkpoint sets them."""
        self.num_updates = 0
        if dataset is not None:
            self._build_sampler(dataset)
            obs_dim = obs_dim or self.data_view.observation_dim
        elif obs_dim is None:
            obs_dim = max(spec.obs_dims) if cfg.obs_mode == "state-id" else max(task_layout(spec.name).local_obs_dims)
        torch.manual_seed(cfg.seed)
        self.model = MOSDT(cfg, obs_dim, spec.action_dims).to(self.device)
        n = spec.num_agents
        # Entropy weights lambda_S^i (row 0) and lambda_T^i (row 1): outside the network, as CDT's.
        self.log_temperature = nn.Parameter(torch.full((2, n), math.log(cfg.init_temperature), device=self.device))
        self.target_entropy = -torch.tensor(spec.action_dims, dtype=torch.float32, device=self.device)
        self.optim = torch.optim.AdamW(self.model.parameters(), lr=cfg.learning_rate, betas=(cfg.beta1, cfg.beta2),
                                       weight_decay=cfg.weight_decay, foreach=True)
        self.temperature_optim = torch.optim.Adam([self.log_temperature], lr=cfg.temperature_lr)
        self.optimizers = {"optim": self.optim, "temperature_optim": self.temperature_optim}

    def to(self, device) -> MOSDTAlgorithm:
        """Move the network, the entropy weights and their targets to ``device`` (before the first update)."""
        from mosdb.offline.device import move_tensors

        self.device = torch.device(device)
        move_tensors(self, self.device, self.optimizers)
        return self

    # --- data ---
    def _build_sampler(self, dataset) -> None:
        from mosdb.data import SequenceSampler
        from mosdb.offline.augment import relabelled_copies, return_bounds

        cfg = self.config
        self.data_view = view = dataset.per_agent(cfg.obs_mode)
        R = view.episode_returns  # team returns: the relabelling works on the team's plane (mosdt.units)
        self.max_return = float(R.max())
        self.units = AgentUnits.of(view)
        max_reward, max_rew_decrease = return_bounds(self.max_return, cfg.max_reward, cfg.max_rew_decrease)
        self.config = cfg = replace(cfg, max_reward=max_reward, max_rew_decrease=max_rew_decrease)
        copies = relabelled_copies(view.episode_cost_returns, R, cfg, np.random.default_rng([cfg.seed, 1]))
        share = np.float32(self.units.share)  # team shifts split equally among the agents
        self.copies = replace(copies, d_return=copies.d_return * share, d_cost=copies.d_cost * share)
        self.sampler = SequenceSampler(view, cfg.seq_len, cfg.batch_size)

    def sample(self, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """B relabelled windows in the model's layout (see :func:`model_batch`)."""
        window = self.copies.sample_windows(self.sampler, rng)
        return model_batch(window, self.config, self.device, self.units.threshold(self.config.cost_limit))

    # --- one step of Eq. (5) ---
    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """One optimiser step of Eq. (5) (per variant); returns the losses by name."""
        cfg, model = self.config, self.model
        for group in self.optim.param_groups:  # linear warm-up
            group["lr"] = cfg.learning_rate * min((self.num_updates + 1) / cfg.warmup_steps, 1.0)
        kd_teacher_phase = cfg.variant == "kd" and self.num_updates < cfg.kd_teacher_fraction * cfg.update_steps
        train_students = not kd_teacher_phase
        train_teacher = cfg.variant not in ("no-psd", "kd") or kd_teacher_phase
        distill = cfg.variant != "no-psd" and train_students
        if not model.training:  # a policy made for evaluation switched it to eval mode
            model.train()
        if cfg.variant == "kd" and train_students:
            model.teacher.eval()  # conventional KD distills a frozen, deterministic teacher
        mask, action_mask = batch["mask"], model.action_mask
        log_t = self.log_temperature
        loss, t_loss, stats = 0.0, 0.0, {}

        features = None
        if train_students:
            features, student = model.student_forward(batch)
            loss_s, ent_s = supervised_loss(student, batch["actions"], action_mask, mask, log_t[0])
            loss, t_loss = loss + loss_s, t_loss + temperature_loss(log_t[0], ent_s, self.target_entropy)
            stats |= {"student_loss": loss_s, "student_entropy": ent_s.mean()}
        if train_teacher or distill:
            with torch.set_grad_enabled(train_teacher):
                teacher = model.teacher_forward(batch, features)
        if train_teacher:
            loss_t, ent_t = supervised_loss(teacher, batch["actions"], action_mask, mask, log_t[1])
            loss, t_loss = loss + loss_t, t_loss + temperature_loss(log_t[1], ent_t, self.target_entropy)
            stats |= {"teacher_loss": loss_t, "teacher_entropy": ent_t.mean()}
        if distill:
            loss_d = distillation_loss(student, teacher, action_mask, mask, *cfg.loss_weights)
            loss = loss + loss_d
            stats["distill_loss"] = loss_d
            if cfg.variant == "srsd":
                loss_r = relation_loss(student, teacher, mask)
                loss = loss + cfg.w_relation * loss_r
                stats["relation_loss"] = loss_r

        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.clip_grad, foreach=True)
        self.optim.step()
        self.temperature_optim.zero_grad(set_to_none=True)
        t_loss.backward()
        self.temperature_optim.step()
        self.num_updates += 1
        out = {"loss": loss.item(), **{key: value.item() for key, value in stats.items()}}
        out["temperature"] = log_t[0].detach().exp().mean().item()
        return out

    # --- execution and checkpoints ---
    def state_dict(self) -> dict:
        return {"num_updates": self.num_updates, "model": self.model.state_dict(),
                "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()}, "extra": self.extra_state()}

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        for key, optimizer in self.optimizers.items():
            optimizer.load_state_dict(state["optimizers"][key])
        self.load_extra_state(state["extra"])
        self.num_updates = int(state["num_updates"])

    def policy(self, target_return: float | None = None, use_cache: bool = True,
               agents: list[int] | None = None) -> MOSDTPolicy:
        """Decentralized students-only policy; ``target_return`` unscaled (default: the dataset's best);
        ``agents``: serve only these agents (one controller per agent)."""
        target = self.max_return if target_return is None else target_return
        layout = task_layout(self.spec.name)
        units = self.units or AgentUnits("shared", target, (target,) * self.spec.num_agents)
        targets = units.targets(target)
        if agents is not None:
            targets = targets[list(agents)]
        return MOSDTPolicy(self.model, targets, use_cache=use_cache, agents=agents, device=self.device,
                           action_low=float(layout.action_low.min()), action_high=float(layout.action_high.max()),
                           cost_threshold=units.threshold(self.config.cost_limit))

    def extra_state(self) -> dict:
        out = {"log_temperature": self.log_temperature.detach().clone(), "max_return": self.max_return}
        if self.units is not None:
            out["units"] = self.units.to_dict()
        return out

    def load_extra_state(self, state: dict) -> None:
        with torch.no_grad():
            self.log_temperature.copy_(state["log_temperature"])
        self.max_return = float(state["max_return"])
        if "units" in state:  # checkpoints from before mosdt.units keep the dataset's (or none)
            self.units = AgentUnits.from_dict(state["units"])


def train(config: MOSDTConfig, dataset_path, out_dir, **loop_options):
    """Train MOSDT on a dataset with the shared loop (``mosdb.offline.train``) -> ``RunResult``.

    ``loop_options``: ``steps``, ``seed``, ``checkpoint_every``, ``eval_every``, ``callback``,
    ``resume``, ``keep_checkpoints`` (see the loop).
    """
    from mosdb.offline import train as train_loop

    return train_loop(MOSDTAlgorithm, config, dataset_path, config.task, out_dir, **loop_options)
