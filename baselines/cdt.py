"""CDT: Constrained Decision Transformer (Liu et al., 2023), as OSRL implements it, trained centrally.

Model (OSRL ``osrl/algorithms/cdt.py``, defaults of ``CDTTrainConfig``): per step the tokens
(return-to-go, cost-to-go, state, action), each a Linear(., 128) plus a learned time-step embedding
with episode_len + seq_len entries; LayerNorm and dropout, 3 pre-LN causal blocks (8 heads, MLP 4x,
GELU), LayerNorm. The action is predicted from the state token by a diagonal Gaussian (linear mean
and log std), the per-step cost flag from the action token by a 2-class log-softmax head, the next
state from the action token (weight 0). Loss: -(mean log pi(a) + T * mean entropy) + 0.02 * cost NLL,
with a learned temperature T (init 0.1, own Adam, target entropy -act_dim). AdamW (1e-4, wd 1e-4),
grad clip 0.25, linear warm-up over 500 steps. Data: return relabelling (``mosdb.offline.augment``) and
cost-weighted trajectory sampling; returns-to-go x 0.1, costs-to-go x 1; the model sees 50 - CTG.

Quirks kept (they define OSRL's CDT): log-likelihood and entropy are means over action dims too
(not sums), while the target entropy is -act_dim; the log std is unbounded (OSRL declares bounds
[-5, 2] and never applies them); the cost NLL is averaged over all B*K positions, padding included;
the 50 - CTG input transform; trajectories with cost return >= 70 are never sampled; acting takes
the Gaussian mean, clamped to the action bounds. Fixed: the cost-class target is (cost > 0) rather
than ``costs.long()`` (a team cost of 2 would be an invalid class); if no trajectory has cost
return < 70, sampling falls back to uniform; no key-padding mask (equivalent: windows are padded
only at the end, and causal attention never lets a real token see a later one).

Same function, less work (checked against :meth:`CDTModel.reference_forward`, OSRL's computation):
the last block computes only the state and action tokens (the only ones read), the next-state
head is skipped while its weight is 0, dropout scales are folded into the adjacent linear maps.
Choices for MOSDB: ``max_reward`` (OSRL sets it per task) defaults to the dataset's largest return
plus 20% of its magnitude and ``max_rew_decrease`` to a sixth of that (OSRL's velocity ratios);
evaluation targets are the caller's (the paper: the dataset's largest return and half of it, at the
cost limit; ``policy()`` defaults to the largest return).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from baselines.common import CentralizedAlgorithm, item, joint_observations, observation_dim, to_tensors
from baselines.networks import TransformerBlock, count_parameters, normal_log_prob
from mosdb.offline.augment import relabelled_copies, return_bounds
from mosdb.offline.transformer import init_gpt_weights, keep_mask


@dataclass
class CDTConfig:
    """CDT hyperparameters: OSRL's defaults, except the paper's batch size of 64."""

    seed: int = 0
    """Seed of weights, sampling and dropout."""
    update_steps: int = 100_000
    """Gradient steps (paper and OSRL: 100k)."""
    batch_size: int = 64
    """Windows per batch (paper A.2; OSRL: 2048)."""
    observation: str = "joint"
    """Model input: 'joint' = agents' actor observations concatenated (Table 4), 'state' = global state."""
    cost_limit: float = 25.0
    """Default evaluation cost target (the paper's threshold c)."""
    reward_scale: float = 0.1
    """Returns-to-go are multiplied by this, in training and in the evaluation target."""
    cost_scale: float = 1.0
    """Costs-to-go are multiplied by this."""
    embedding_dim: int = 128
    """Token width."""
    num_layers: int = 3
    """Transformer blocks."""
    num_heads: int = 8
    """Attention heads."""
    seq_len: int = 10
    """Context length K in steps (4K tokens)."""
    episode_len: int = 0
    """Entries of the time-step embedding minus seq_len; 0: the task's episode length."""
    attention_dropout: float = 0.1
    """Dropout on attention weights."""
    residual_dropout: float = 0.1
    """Dropout on each block's attention and MLP outputs."""
    embedding_dropout: float = 0.1
    """Dropout after the embedding LayerNorm."""
    cost_transform: float = 50.0
    """The model sees cost_transform - CTG (OSRL's ``cost_transform``)."""
    init_temperature: float = 0.1
    """Initial entropy temperature T."""
    learning_rate: float = 1e-4
    """AdamW learning rate."""
    beta1: float = 0.9
    """AdamW beta1."""
    beta2: float = 0.999
    """AdamW beta2."""
    weight_decay: float = 1e-4
    """AdamW weight decay."""
    clip_grad: float = 0.25
    """Gradient-norm clip."""
    lr_warmup_steps: int = 500
    """Linear learning-rate warm-up steps."""
    temperature_lr: float = 1e-4
    """Adam learning rate of log T (hard-coded in OSRL)."""
    loss_cost_weight: float = 0.02
    """Weight of the cost-flag NLL."""
    loss_state_weight: float = 0.0
    """Weight of the next-state MSE (0: not computed)."""
    augment_percent: float = 0.2
    """Relabelled trajectories added, as a fraction of those the grid filter keeps."""
    deg: int = 1
    """Degree of the Pareto-frontier polynomial (OSRL's velocity tasks: 1)."""
    max_reward: float = 0.0
    """Upper bound of relabelled returns; 0: the dataset's largest return + 20% of its magnitude."""
    min_reward: float = 1.0
    """Relabelled returns lie at least this far above the frontier."""
    max_rew_decrease: float = 0.0
    """Re-draw radius in return; 0: max_reward / 6 (OSRL's velocity tasks: about 1/6)."""
    beta: float = 1.0
    """Re-draw weights are 1 / (distance + beta)."""
    cost_sample: bool = True
    """Weight trajectories by max(0, cost_sample_limit - cost return)."""
    cost_sample_limit: float = 70.0
    """OSRL's 70 in the cost-sampling weight."""


class CDTModel(nn.Module):
    """The CDT network. Inputs (B, K, ...): states, actions, returns_to_go, costs_to_go, timesteps."""

    def __init__(self, state_dim: int, action_dim: int, c: CDTConfig, episode_len: int):
        super().__init__()
        E = c.embedding_dim
        self.seq_len, self.embedding_dim, self.cost_offset = c.seq_len, E, c.cost_transform
        self.embedding_dropout = c.embedding_dropout
        self.emb_norm, self.out_norm = nn.LayerNorm(E), nn.LayerNorm(E)
        self.timestep_emb = nn.Embedding(episode_len + c.seq_len, E)
        self.state_emb, self.action_emb = nn.Linear(state_dim, E), nn.Linear(action_dim, E)
        self.cost_emb, self.return_emb = nn.Linear(1, E), nn.Linear(1, E)
        self.blocks = nn.ModuleList([TransformerBlock(E, c.num_heads, c.attention_dropout, c.residual_dropout)
                                     for _ in range(c.num_layers)])
        self.mu, self.log_std = nn.Linear(E, action_dim), nn.Linear(E, action_dim)  # OSRL's DiagGaussianActor
        self.state_pred_head = nn.Linear(E, state_dim)
        self.cost_pred_head = nn.Linear(E, 2)
        # OSRL's DiagGaussianActor init (orthogonal) is overwritten by this, as in OSRL.
        self.apply(init_gpt_weights)

    def forward(self, states, actions, returns_to_go, costs_to_go, timesteps):
        """The action mean and log std (B, K, A) from the state tokens, the cost-flag log-probs
        (B, K, 2) and the features (B, K, E) of the action tokens."""
        B, K = states.shape[:2]
        E = self.embedding_dim
        tokens = torch.stack([self.return_emb(returns_to_go.unsqueeze(-1)),
                              self.cost_emb((self.cost_offset - costs_to_go).unsqueeze(-1)),
                              self.state_emb(states), self.action_emb(actions)], dim=2)  # (B, K, 4, E)
        x = (tokens + self.timestep_emb(timesteps).unsqueeze(2)).reshape(B, 4 * K, E)
        p = self.embedding_dropout if self.training else 0.0
        if p:  # dropout's 1 / (1 - p) folded into the LayerNorm's affine map
            x = F.layer_norm(x, (E,), self.emb_norm.weight / (1 - p), self.emb_norm.bias / (1 - p))
            x = x * keep_mask(x, p)
        else:
            x = self.emb_norm(x)
        for block in self.blocks[:-1]:
            x = block(x)
        # Only the state and action tokens' outputs are read: the last block computes just those.
        readout = (4 * torch.arange(K, device=x.device)[:, None] + torch.tensor([2, 3], device=x.device)).flatten()
        x = self.out_norm(self.blocks[-1](x, queries=readout)).view(B, K, 2, E)
        state_feature, action_feature = x[:, :, 0], x[:, :, 1]
        cost_logp = F.log_softmax(self.cost_pred_head(action_feature), dim=-1)
        return self.mu(state_feature), self.log_std(state_feature), cost_logp, action_feature

    def reference_forward(self, states, actions, returns_to_go, costs_to_go, timesteps, padding_mask=None):
        """OSRL's ``CDT.forward`` step by step (per-token time embedding, stacked and permuted
        sequence, ``nn.MultiheadAttention`` with causal and key-padding masks, ``nn.Dropout``, final
        LayerNorm on every token): the function :meth:`forward` must equal, and the perf baseline.
        Returns (mu, log_std, cost log-probs, next-state predictions)."""
        B, K = states.shape[:2]
        t = self.timestep_emb(timesteps)
        seq = [self.return_emb(returns_to_go.unsqueeze(-1)) + t,
               self.cost_emb((self.cost_offset - costs_to_go.detach()).unsqueeze(-1)) + t,
               self.state_emb(states) + t, self.action_emb(actions) + t]
        x = torch.stack(seq, dim=1).permute(0, 2, 1, 3).reshape(B, 4 * K, self.embedding_dim)
        if padding_mask is not None:
            padding_mask = torch.stack([padding_mask] * 4, dim=1).permute(0, 2, 1).reshape(B, -1)
        x = F.dropout(self.emb_norm(x), self.embedding_dropout, self.training)
        for block in self.blocks:
            x = block.reference_forward(x, padding_mask)
        x = self.out_norm(x).reshape(B, K, 4, self.embedding_dim).permute(0, 2, 1, 3)
        state_feature, action_feature = x[:, 2], x[:, 3]
        cost_logp = F.log_softmax(self.cost_pred_head(action_feature), dim=-1)
        return self.mu(state_feature), self.log_std(state_feature), cost_logp, self.state_pred_head(action_feature)


def cdt_loss(model: CDTModel, batch: dict[str, torch.Tensor], temperature: torch.Tensor,
             c: CDTConfig) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
    """OSRL's CDT loss on one batch. Returns (model loss, batch entropy, stats)."""
    mask = batch["mask"]
    mu, log_std, cost_logp, action_feature = model(
        batch["observations"], batch["actions"], batch["returns_to_go"], batch["costs_to_go"], batch["timesteps"])
    w = mask.unsqueeze(-1).to(mu.dtype)  # (B, K, 1)
    valid = w.sum() * mu.shape[-1]
    log_likelihood = (normal_log_prob(batch["actions"], mu, log_std) * w).sum() / valid
    entropy = ((0.5 + 0.5 * math.log(2 * math.pi) + log_std) * w).sum() / valid
    act_loss = -(log_likelihood + temperature.detach() * entropy)
    flags = (batch["costs"] > 0).long()
    cost_nll = -(cost_logp.gather(-1, flags.unsqueeze(-1)).squeeze(-1) * mask).mean()
    loss = act_loss + c.loss_cost_weight * cost_nll
    stats = {"loss": loss, "act_loss": act_loss, "nll": -log_likelihood, "entropy": entropy, "cost_loss": cost_nll}
    if c.loss_state_weight:
        state_pred = model.state_pred_head(action_feature)
        state_loss = ((state_pred[:, :-1] - batch["observations"][:, 1:]) ** 2 * w[:, :-1]).mean()
        loss = loss + c.loss_state_weight * state_loss
        stats["state_loss"] = state_loss
    return loss, entropy, stats


class CDT(CentralizedAlgorithm):
    """CDT on the joint view: ``update`` is one OSRL ``train_one_step``."""

    name = "cdt"
    config_class = CDTConfig

    def __init__(self, config: CDTConfig, spec, dataset=None):
        episode_len = config.episode_len or spec.episode_len
        super().__init__(replace(config, episode_len=episode_len), spec)
        c = self.config
        self.model = CDTModel(observation_dim(spec, c.observation), sum(spec.action_dims), c, episode_len)
        self.log_temperature = nn.Parameter(torch.tensor(math.log(c.init_temperature)))
        self.optim = torch.optim.AdamW(self.model.parameters(), lr=c.learning_rate, betas=(c.beta1, c.beta2),
                                       weight_decay=c.weight_decay, foreach=True)
        self.temperature_optim = torch.optim.Adam([self.log_temperature], lr=c.temperature_lr)
        self.target_entropy = -float(sum(spec.action_dims))
        self.modules = {"model": self.model}
        self.optimizers = {"optim": self.optim, "temperature_optim": self.temperature_optim}
        self.max_return = 0.0
        if dataset is not None:
            self._build_sampler(dataset)

    def _build_sampler(self, dataset) -> None:
        from mosdb.data import SequenceSampler

        c = self.config
        view = dataset.centralized()
        R, C = view.episode_returns, view.episode_cost_returns
        self.max_return = float(R.max())
        max_reward, max_rew_decrease = return_bounds(self.max_return, c.max_reward, c.max_rew_decrease)
        self.config = c = replace(c, max_reward=max_reward, max_rew_decrease=max_rew_decrease)
        self.copies = relabelled_copies(C, R, c, np.random.default_rng([c.seed, 1]))
        self.sampler = SequenceSampler(view, c.seq_len, c.batch_size)

    def sample(self, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """One batch of B windows of K steps (real or relabelled trajectories), scaled, as tensors."""
        c = self.config
        b = self.copies.sample_windows(self.sampler, rng)
        b["returns_to_go"] = b["returns_to_go"] * c.reward_scale
        b["costs_to_go"] = b["costs_to_go"] * c.cost_scale
        b["observations"] = joint_observations(b["observations"], self.spec, c.observation)
        return to_tensors(b)

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        c = self.config
        self.model.train()  # acting (evaluation between updates) switches to eval mode
        lr_scale = min((self.num_updates + 1) / c.lr_warmup_steps, 1.0)  # OSRL's LambdaLR warm-up
        for group in self.optim.param_groups:
            group["lr"] = c.learning_rate * lr_scale
        loss, entropy, stats = cdt_loss(self.model, batch, self.log_temperature.exp(), c)
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), c.clip_grad, foreach=True)
        self.optim.step()
        temperature_loss = self.log_temperature.exp() * (entropy.detach() - self.target_entropy)
        self.temperature_optim.zero_grad(set_to_none=True)
        temperature_loss.backward()
        self.temperature_optim.step()
        self.num_updates += 1
        out = {k: item(v) for k, v in stats.items()}
        out["temperature"] = item(self.log_temperature.exp())
        return out

    def policy(self, target_return: float | None = None, target_cost: float | None = None) -> CDTPolicy:
        """Batched acting policy; targets in unscaled units (default: the dataset's best return, cost_limit)."""
        target_return = self.max_return if target_return is None else target_return
        target_cost = self.config.cost_limit if target_cost is None else target_cost
        return CDTPolicy(self, target_return, target_cost)

    def extra_state(self) -> dict:
        return {"log_temperature": self.log_temperature.detach().clone(), "max_return": self.max_return}

    def load_extra_state(self, state: dict) -> None:
        with torch.no_grad():
            self.log_temperature.copy_(state["log_temperature"])
        self.max_return = float(state["max_return"])


class CDTPolicy:
    """Autoregressive acting over the last K steps, for N environments at once.

    Each environment's history is kept left-aligned (as in training), so rows of different ages run
    in one forward pass without masks. Returns-to-go and costs-to-go start at the targets and drop by
    each step's team reward and cost (``observe``).
    """

    view = "centralized"

    def __init__(self, algo: CDT, target_return: float, target_cost: float):
        self.algo, self.model, self.c = algo, algo.model, algo.config
        self.target_return, self.target_cost = target_return, target_cost
        self.state_dim = self.model.state_emb.in_features
        self.action_dim = self.model.action_emb.in_features

    def reset(self, num_envs: int) -> None:
        K = self.c.seq_len
        self.states = np.zeros((num_envs, K, self.state_dim), dtype=np.float32)
        self.actions = np.zeros((num_envs, K, self.action_dim), dtype=np.float32)
        self.rtg = np.zeros((num_envs, K), dtype=np.float32)
        self.ctg = np.zeros((num_envs, K), dtype=np.float32)
        self.timesteps = np.zeros((num_envs, K), dtype=np.int64)
        self.length = np.zeros(num_envs, dtype=np.int64)  # filled positions
        self.t = np.zeros(num_envs, dtype=np.int64)  # step within the episode
        self.next_rtg = np.full(num_envs, self.target_return * self.c.reward_scale, dtype=np.float32)
        self.next_ctg = np.full(num_envs, self.target_cost * self.c.cost_scale, dtype=np.float32)

    @torch.no_grad()
    def act(self, states: np.ndarray) -> np.ndarray:
        """states (N, S) global states -> joint actions (N, A), the Gaussian mean clamped to [-1, 1]."""
        K, N = self.c.seq_len, len(states)
        full = self.length == K
        for buf in (self.states, self.actions, self.rtg, self.ctg, self.timesteps):
            buf[full] = np.roll(buf[full], -1, axis=1)
        pos = np.minimum(self.length, K - 1)
        rows = np.arange(N)
        self.states[rows, pos] = joint_observations(states, self.algo.spec, self.c.observation)
        self.actions[rows, pos] = 0.0
        self.rtg[rows, pos], self.ctg[rows, pos] = self.next_rtg, self.next_ctg
        self.timesteps[rows, pos] = np.minimum(self.t, self.model.timestep_emb.num_embeddings - 1)
        self.length = pos + 1
        self.model.eval()
        device = self.algo.device
        mu = self.model(*(torch.from_numpy(a).to(device) for a in (self.states, self.actions, self.rtg, self.ctg,
                                                                 self.timesteps)))[0]
        action = mu[torch.from_numpy(rows).to(device), torch.from_numpy(pos).to(device)].clamp(-1.0, 1.0).cpu().numpy()
        self.actions[rows, pos] = action
        return action

    def observe(self, rewards: np.ndarray, costs: np.ndarray, done: np.ndarray) -> None:
        """Step the targets by the team reward and cost (N,); restart the rows whose episode ended."""
        self.next_rtg = self.rtg[np.arange(len(done)), self.length - 1] - rewards * self.c.reward_scale
        self.next_ctg = self.ctg[np.arange(len(done)), self.length - 1] - costs * self.c.cost_scale
        self.t += 1
        self.length[done], self.t[done] = 0, 0
        self.next_rtg[done] = self.target_return * self.c.reward_scale
        self.next_ctg[done] = self.target_cost * self.c.cost_scale


def count_params(spec, config: CDTConfig | None = None) -> dict[str, int]:
    """Total = every network parameter (Table 4 "TP"); execution = without the state- and
    cost-prediction heads, which acting never uses (Table 4 "EP")."""
    model = CDT(config or CDTConfig(), spec).model
    total = count_parameters(model)
    return {"total": total, "execution": total - count_parameters(model.state_pred_head, model.cost_pred_head)}
