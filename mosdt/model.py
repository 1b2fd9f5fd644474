"""MOSDT's networks (paper section 3, Appendix A.1): the shared student, the teacher, the heads.

Shapes: B batch, n agents, K steps in the window, k tokens per step (3: RB, o, a; 4 when return and
cost are separate tokens), T = k*K tokens, D = 128 the token width, O observation dim, A the
largest agent action dim (smaller agents are zero-padded and masked in the losses).

Blocks are the decision-transformer block shared with CDT (``mosdb.offline.transformer``).
All agents go through one student forward pass: the agent axis is folded into the batch axis.
The teacher reads the sum over agents of the students' refined token features (Eq. 2) and owns only
its transformer blocks, its final LayerNorm and one projector and action head per agent.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from mosdb.offline.transformer import TransformerBlock, dropout, init_gpt_weights
from mosdt.config import MOSDTConfig


class AgentLinear(nn.Module):
    """``copies`` independent linear layers applied along the agent axis (dim 1) of (B, n, ..., in).

    With one copy it is an ordinary shared ``nn.Linear``; with n copies agent i uses layer i (or,
    given ``agents``, position j of the agent axis uses layer ``agents[j]``). Initialised like ``nn.Linear``.
    """

    def __init__(self, copies: int, in_dim: int, out_dim: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(copies, out_dim, in_dim))
        self.bias = nn.Parameter(torch.empty(copies, out_dim))
        bound = 1.0 / math.sqrt(in_dim)
        for i in range(copies):
            nn.init.kaiming_uniform_(self.weight[i], a=math.sqrt(5))
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor, agents: list[int] | None = None) -> torch.Tensor:
        if self.weight.shape[0] == 1:
            return F.linear(x, self.weight[0], self.bias[0])
        weight, bias = (self.weight, self.bias) if agents is None else (self.weight[agents], self.bias[agents])
        shape = x.shape
        out = torch.einsum("bnmi,noi->bnmo", x.reshape(shape[0], shape[1], -1, shape[-1]), weight)
        return (out + bias[None, :, None]).reshape(*shape[:-1], -1)


class PolicyOut(NamedTuple):
    """What a student or the teacher emits for each agent's observation tokens."""

    feature: torch.Tensor
    """(B, n, K, D) projected observation feature (the F_o of Eq. 4)."""
    mean: torch.Tensor
    """(B, n, K, A) Gaussian mean of the action."""
    log_std: torch.Tensor
    """(B, n, K, A) Gaussian log std."""

    def detach(self) -> PolicyOut:
        return PolicyOut(*(t.detach() for t in self))


class PolicyHead(nn.Module):
    """Feature projector (Linear + GELU) and Gaussian action head (mean and log-std linears).

    ``projectors`` / ``heads``: 1 (shared by all agents) or n (one per agent, along dim 1).
    """

    def __init__(self, cfg: MOSDTConfig, action_dim: int, projectors: int = 1, heads: int = 1):
        super().__init__()
        self.copies = max(projectors, heads)
        self.projector = AgentLinear(projectors, cfg.embed_dim, cfg.embed_dim)
        self.mean = AgentLinear(heads, cfg.embed_dim, action_dim)
        self.log_std = AgentLinear(heads, cfg.embed_dim, action_dim)
        self.log_std_bounds = (cfg.log_std_min, cfg.log_std_max)

    def forward(self, tokens: torch.Tensor, agents: list[int] | None = None) -> PolicyOut:
        """tokens (B, m, K, D) refined observation tokens of all n agents, or of ``agents`` only, or
        (m = 1) one joint sequence that every agent's projector reads -> PolicyOut (B, m or n, K, ...)."""
        if agents is None and tokens.shape[1] < self.copies:
            tokens = tokens.expand(-1, self.copies, -1, -1)
        feature = F.gelu(self.projector(tokens, agents))
        return PolicyOut(feature, self.mean(feature, agents),
                         self.log_std(feature, agents).clamp(*self.log_std_bounds))


class Student(nn.Module):
    """A decision transformer over one agent's trajectory: encoders, blocks, final LN, policy head.

    ``ENCODERS``, ``TRANSFORMER`` and ``HEAD`` name its parts (the partial-sharing ablations tie parts
    of per-agent students together).

    Inputs carry an agent axis (B, m, K, ...) that is folded into the batch for the blocks, so all
    agents share one forward pass. The ``kd`` variant reuses this network as its centralized
    teacher on the joint view (m = 1, joint obs and actions, one projector and head per agent).
    """

    ENCODERS = ("return_embed", "cost_embed", "obs_embed", "action_embed", "time_embed", "embed_ln")
    TRANSFORMER = ("blocks", "out_ln")
    HEAD = ("head",)

    def __init__(self, cfg: MOSDTConfig, obs_dim: int, action_dim: int, num_layers: int,
                 projectors: int = 1, heads: int = 1, action_input_dim: int | None = None):
        super().__init__()
        dim = cfg.embed_dim
        self.tokens_per_step = cfg.tokens_per_step
        # CBE (Eq. 8): 64-d return and 64-d safety features concatenated into one 128-d token;
        # without the safety embedding, each is a 128-d token of its own (as CDT).
        scalar_dim = dim // 2 if self.tokens_per_step == 3 else dim
        self.return_embed = nn.Linear(1, scalar_dim)
        self.cost_embed = nn.Linear(1, scalar_dim)
        self.obs_embed = nn.Linear(obs_dim, dim)
        self.action_embed = nn.Linear(action_input_dim or action_dim, dim)
        self.time_embed = nn.Embedding(cfg.episode_len + cfg.seq_len, dim)
        self.embed_ln = nn.LayerNorm(dim)
        self.dropout = cfg.dropout
        self.blocks = nn.ModuleList([TransformerBlock(dim, cfg.num_heads, cfg.dropout, cfg.dropout)
                                     for _ in range(num_layers)])
        self.out_ln = nn.LayerNorm(dim)
        self.head = PolicyHead(cfg, action_dim, projectors, heads)

    def embed(self, returns, costs, obs, actions, timesteps) -> torch.Tensor:
        """Token embeddings (..., k, D) for each step, in the order (R ⊕ B or R, B), o, a.

        returns, costs (...,), obs (..., O), actions (..., A), timesteps (...,) int.
        """
        time = self.time_embed(timesteps)
        r = self.return_embed(returns.unsqueeze(-1))
        c = self.cost_embed(costs.unsqueeze(-1))
        lead = [torch.cat([r, c], -1)] if self.tokens_per_step == 3 else [r, c]
        return torch.stack([*lead, self.obs_embed(obs), self.action_embed(actions)], -2) + time.unsqueeze(-2)

    def forward(self, returns, costs, obs, actions, timesteps, attn_mask: torch.Tensor | None = None,
                agents: list[int] | None = None) -> tuple[torch.Tensor, PolicyOut]:
        """returns, costs (B, m, K), obs (B, m, K, O), actions (B, m, K, A), timesteps (B, K).

        Returns the refined features (B, m, T, D) of every token (Eq. 2's F^i) and the policy output.
        ``attn_mask`` (T, T) bool replaces the causal mask (the execution tests use a banded one);
        ``agents``: which agents the m sequences belong to (per-agent heads), default all.
        """
        b, m, steps = returns.shape
        tokens = self.embed(returns, costs, obs, actions, timesteps.unsqueeze(1).expand(b, m, steps))
        x = dropout(self.embed_ln(tokens.reshape(b * m, steps * self.tokens_per_step, -1)), self.dropout, self.training)
        for block in self.blocks:
            x = block(x, attn_mask=attn_mask)
        features = self.out_ln(x).reshape(b, m, steps * self.tokens_per_step, -1)
        return features, self.head(features[:, :, self.tokens_per_step - 2 :: self.tokens_per_step], agents)


class Teacher(nn.Module):
    """The centralized teacher of PSD: blocks over the agent-summed student features (Eq. 2),
    a final LayerNorm, and a projector and action head per agent."""

    def __init__(self, cfg: MOSDTConfig, num_agents: int, action_dim: int):
        super().__init__()
        self.tokens_per_step = cfg.tokens_per_step
        self.blocks = nn.ModuleList([TransformerBlock(cfg.embed_dim, cfg.num_heads, cfg.dropout, cfg.dropout)
                                     for _ in range(cfg.teacher_layers)])
        self.out_ln = nn.LayerNorm(cfg.embed_dim)
        self.head = PolicyHead(cfg, action_dim, projectors=num_agents, heads=num_agents)

    def forward(self, features: torch.Tensor) -> PolicyOut:
        """features (B, n, T, D) from the students -> PolicyOut (B, n, K, ...)."""
        k = self.tokens_per_step
        x = features.sum(1)
        for block in self.blocks[:-1]:
            x = block(x)
        # Only the observation tokens' outputs are read: the last block computes just those.
        x = self.blocks[-1](x, queries=slice(k - 2, None, k))
        return self.head(self.out_ln(x)[:, None])


class MOSDT(nn.Module):
    """Students (one shared, or one per agent for ``no-ps``) and the teacher of the chosen variant.

    ``action_dims``: each agent's action dim; actions are padded to the largest.
    Batches are dicts of tensors with the agent axis second: ``returns``, ``costs`` (B, n, K),
    ``observations`` (B, n, K, O), ``actions`` (B, n, K, A), ``timesteps`` (B, K).
    """

    def __init__(self, cfg: MOSDTConfig, obs_dim: int, action_dims: Sequence[int]):
        super().__init__()
        if not cfg.student_layers or not cfg.teacher_layers:
            raise ValueError("MOSDT needs a resolved config: call cfg.resolved(task) first")
        num_agents, action_dim = len(action_dims), max(action_dims)
        self.cfg, self.num_agents = cfg, num_agents
        self.register_buffer("action_mask", torch.arange(action_dim) < torch.tensor(action_dims)[:, None])
        """(n, A) bool: which of the padded action dims each agent has."""
        copies = num_agents if cfg.sharing in ("none", "transformer", "encoders") else 1
        heads = num_agents if cfg.sharing == "heads" else 1
        projectors = num_agents if cfg.sharing == "projectors" else 1
        self.students = nn.ModuleList([Student(cfg, obs_dim, action_dim, cfg.student_layers, heads=heads,
                                               projectors=projectors) for _ in range(copies)])
        # Partial-sharing ablations: one student per agent whose other parts are the same modules.
        shared = {"transformer": Student.ENCODERS + Student.HEAD, "encoders": Student.TRANSFORMER + Student.HEAD}
        for part in shared.get(cfg.sharing, ()):
            for student in self.students[1:]:
                setattr(student, part, getattr(self.students[0], part))
        if cfg.variant == "kd":
            self.teacher = Student(cfg, num_agents * obs_dim, action_dim, cfg.kd_teacher_layers, projectors=num_agents,
                                   heads=num_agents, action_input_dim=num_agents * action_dim)
        else:
            self.teacher = Teacher(cfg, num_agents, action_dim)
        self.apply(init_gpt_weights)  # CDT's (OSRL's) initialisation, as the paper's MOSDT follows CDT
        for module in self.modules():  # the per-agent linears too
            if isinstance(module, AgentLinear):
                nn.init.normal_(module.weight, mean=0.0, std=0.02)
                nn.init.zeros_(module.bias)

    def student_forward(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, PolicyOut]:
        """Every agent's student: refined features (B, n, T, D) and PolicyOut (B, n, K, ...)."""
        keys = ("returns", "costs", "observations", "actions")
        if len(self.students) == 1:
            return self.students[0](*(batch[key] for key in keys), batch["timesteps"])
        outs = [student(*(batch[key][:, i : i + 1] for key in keys), batch["timesteps"])
                for i, student in enumerate(self.students)]
        features = torch.cat([f for f, _ in outs], 1)
        return features, PolicyOut(*(torch.cat(parts, 1) for parts in zip(*(o for _, o in outs), strict=True)))

    def teacher_forward(self, batch: dict[str, torch.Tensor], features: torch.Tensor) -> PolicyOut:
        """The teacher's PolicyOut (B, n, K, ...): from the student features (Eq. 2), or for ``kd``
        from the joint view (agent-0 return and cost, concatenated observations and actions)."""
        if self.cfg.variant != "kd":
            return self.teacher(features.detach() if self.cfg.variant == "detach" else features)
        joint = [batch["returns"][:, :1], batch["costs"][:, :1],
                 batch["observations"].transpose(1, 2).flatten(-2).unsqueeze(1),
                 batch["actions"].transpose(1, 2).flatten(-2).unsqueeze(1)]
        return self.teacher(*joint, batch["timesteps"])[1]

    def execution_parameters(self) -> list[nn.Parameter]:
        """The parameters decentralized execution needs (the students)."""
        return list(self.students.parameters())
