"""Decentralized execution of MOSDT (Algorithm 2): the students alone, B = 0 throughout.

Every (environment, agent) pair is one row of a batch; agent i's row holds only agent i's own
returns, observations and actions, so its action depends on nothing else. A policy may serve a
subset of the agents (``agents=[i]``: what agent i's own controller runs). Attention is banded:
a token sees itself and the k*K - 2 tokens before it, which for the observation token o_t is
exactly the last K steps (CDT's context window; K-step training windows under the causal mask are
the same thing).

With ``use_cache`` (the default) each block keeps a rolling key/value cache, and a step feeds only
the k new tokens [a_{t-1}, (R ⊕ B)_t, o_t]. This equals recomputing the whole episode with the
banded mask (tested), and for a one-layer student also equals recomputing only the last K steps.
A deeper student sees further back through its lower layers, as any sliding-window transformer
with a rolling cache does. ``use_cache=False`` recomputes the last K steps, as CDT's rollout does
(the latency reference).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from mosdt.model import MOSDT, Student

_FORGOTTEN = -(10**9)  # token index of empty or previous-episode cache slots: never attended


class _Group:
    """One student, the agents it serves here, and its key/value ring buffers (one per block)."""

    def __init__(self, student: Student, agents: list[int], positions: list[int], num_envs: int, slots: int,
                 device):
        self.student, self.agents, self.positions = student, agents, positions
        rows = num_envs * len(agents)
        heads, dim = student.blocks[0].num_heads, student.obs_embed.out_features
        shape = (len(student.blocks), rows, heads, slots, dim // heads)
        self.keys = torch.zeros(shape, device=device)
        self.values = torch.zeros(shape, device=device)
        self.slot_index = torch.full((rows, slots), _FORGOTTEN, dtype=torch.long, device=device)
        """(rows, slots) token index held in each slot (step s's token j has index k*s + j)."""

    def rows(self, x: torch.Tensor) -> torch.Tensor:
        """(N, m, ...) per-agent tensor -> (N * len(agents), ...) rows of this group."""
        x = x[:, self.positions]
        return x.reshape(-1, *x.shape[2:])


class MOSDTPolicy:
    """Acts in a vector env: ``reset(num_envs)``, ``act(obs (N, m, O)) -> (N, m, A)``,
    ``observe(rewards (N, m), costs (N, m), done (N,))`` (``mosdb.offline.Policy``), m = len(agents).

    ``target_return``: the initial return-to-go R^i (unscaled; Appendix A.2 runs the dataset's
    maximum return and half of it): one number for every agent, or one per served agent (see
    :mod:`mosdt.units`). The safety signal is B = 0 throughout; without CBE the cost-to-go starts at
    ``cost_threshold`` (c^i, default the limit) and falls by each step's cost, as in CDT.
    """

    def __init__(self, model: MOSDT, target_return: float | Sequence[float], use_cache: bool = True,
                 agents: Sequence[int] | None = None, action_low: float = -1.0, action_high: float = 1.0,
                 device: str | torch.device = "cpu", cost_threshold: float | None = None):
        self.model = model.eval()
        self.cfg = cfg = model.cfg
        self.view = "per-agent" if cfg.obs_mode == "state-id" else "local"
        self.target_return = torch.as_tensor(np.asarray(target_return, dtype=np.float32), device=device)
        self.cost_threshold = cfg.cost_limit if cost_threshold is None else float(cost_threshold)
        self.use_cache = use_cache
        self.bounds = (action_low, action_high)
        self.device = torch.device(device)
        self.k, self.K = cfg.tokens_per_step, cfg.seq_len
        self.agents = list(range(model.num_agents)) if agents is None else list(agents)
        self.action_mask = model.action_mask[self.agents]
        if len(model.students) == 1:
            self.assignment = [(model.students[0], self.agents, list(range(len(self.agents))))]
        else:
            self.assignment = [(model.students[i], [i], [j]) for j, i in enumerate(self.agents)]
        self.num_envs = 0

    # --- episode bookkeeping ---
    def reset(self, num_envs: int) -> None:
        """Start ``num_envs`` fresh episodes."""
        m, K, A = len(self.agents), self.K, self.action_mask.shape[1]
        obs_dim = self.model.students[0].obs_embed.in_features
        self.num_envs, self.calls = num_envs, 0
        slots = self.k * (K + 1)  # see _act_cached
        self.groups = [_Group(s, a, p, num_envs, slots, self.device) for s, a, p in self.assignment]
        zeros = lambda *shape: torch.zeros(shape, device=self.device)  # noqa: E731
        self.timestep = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        self.returns = zeros(num_envs, m) + self.target_return * self.cfg.reward_scale
        self.costs = zeros(num_envs, m) + self._cost_start()
        self.prev_action = zeros(num_envs, m, A)
        # the last K steps, oldest first (used without the cache)
        self.history = {"returns": zeros(num_envs, m, K), "costs": zeros(num_envs, m, K),
                        "observations": zeros(num_envs, m, K, obs_dim), "actions": zeros(num_envs, m, K, A)}

    def _cost_start(self) -> float:
        return 0.0 if self.cfg.binary_cost else self.cost_threshold * self.cfg.cost_scale

    def observe(self, rewards: np.ndarray, costs: np.ndarray, done: np.ndarray) -> None:
        """Step the return-to-go (and, without CBE, the cost-to-go); restart finished episodes."""
        self.returns -= torch.as_tensor(rewards, dtype=torch.float32, device=self.device) * self.cfg.reward_scale
        if not self.cfg.binary_cost:
            self.costs -= torch.as_tensor(costs, dtype=torch.float32, device=self.device) * self.cfg.cost_scale
        self.timestep += 1
        done = torch.as_tensor(np.asarray(done, dtype=bool), device=self.device)
        if done.any():
            self.timestep[done] = 0
            self.returns[done] = self.target_return * self.cfg.reward_scale
            self.costs[done] = self._cost_start()
            self.prev_action[done] = 0.0
            for value in self.history.values():
                value[done] = 0.0
            for group in self.groups:
                group.slot_index[done.repeat_interleave(len(group.agents))] = _FORGOTTEN

    @torch.no_grad()
    def act(self, observations: np.ndarray) -> np.ndarray:
        """observations (N, m, O) -> actions (N, m, A) float32: Gaussian means, clipped, padding 0."""
        if self.model.training:  # training may have resumed since the last call
            self.model.eval()
        obs = torch.as_tensor(observations, dtype=torch.float32, device=self.device)
        t = self.timestep.clamp(max=self.cfg.episode_len + self.K - 1)
        means = [self._act_cached(g, obs, t) if self.use_cache else self._act_window(g, obs, t) for g in self.groups]
        means = means[0] if len(means) == 1 else torch.cat(means, 1)
        self.prev_action = means.clamp(*self.bounds) * self.action_mask
        self.calls += 1
        return self.prev_action.cpu().numpy().copy()  # observe() edits prev_action in place

    # --- incremental inference ---
    def _act_cached(self, group: _Group, obs: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        k, student = self.k, group.student
        # The ring holds K+1 steps of tokens: writing this call's k tokens over the oldest ones
        # never removes a key that one of them attends to (a_{t-1} reaches back k*K - 2 tokens).
        start = (self.calls % (self.K + 1)) * k
        where = slice(start, start + k)
        t_rows = t.repeat_interleave(len(group.agents))  # for the timestep embedding (clamped)
        prev = student.action_embed(group.rows(self.prev_action)) + student.time_embed((t_rows - 1).clamp(min=0))
        now = student.embed(group.rows(self.returns), group.rows(self.costs), group.rows(obs),
                            group.rows(self.prev_action), t_rows)[:, :-1]  # (R ⊕ B)_t (or R_t, C_t), o_t
        x = student.embed_ln(torch.cat([prev[:, None], now], 1))  # a_{t-1}, ..., o_t
        # a_{-1} of a fresh episode gets index -1: it attends to itself only and is never a key
        step = self.timestep.repeat_interleave(len(group.agents))
        query = k * step[:, None] - 1 + torch.arange(k, device=self.device)
        group.slot_index[:, where] = query
        key = group.slot_index[:, None, :]
        gap = query[:, :, None] - key
        mask = ((gap == 0) | ((key >= 0) & (gap >= 0) & (gap <= k * self.K - 2)))[:, None]
        for layer, block in enumerate(student.blocks):
            x = block(x, attn_mask=mask, cache=(group.keys[layer], group.values[layer], where))
        token = student.out_ln(x[:, -1]).reshape(self.num_envs, len(group.agents), 1, -1)  # o_t
        return student.head(token, group.agents).mean[:, :, 0]

    # --- reference: recompute the last K steps (CDT's rollout) ---
    def _act_window(self, group: _Group, obs: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        h, K = self.history, self.K
        if group is self.groups[0]:  # write step t into the shared history once per call
            pos = t.clamp(max=K - 1)  # step t's position; windows are left-aligned, as in training
            full = t >= K
            for value in h.values():
                value[full] = value[full].roll(-1, dims=2)
            envs = torch.arange(self.num_envs, device=self.device)
            started = t > 0
            h["actions"][envs[started], :, pos[started] - 1] = self.prev_action[started]
            h["actions"][envs, :, pos] = 0.0
            h["returns"][envs, :, pos], h["costs"][envs, :, pos] = self.returns, self.costs
            h["observations"][envs, :, pos] = obs
            self._pos = pos
        pos = self._pos
        steps = (t - pos)[:, None] + torch.arange(K, device=self.device)
        timesteps = steps.clamp(max=self.cfg.episode_len + K - 1)
        p = group.positions
        _, out = group.student(h["returns"][:, p], h["costs"][:, p], h["observations"][:, p], h["actions"][:, p],
                               timesteps, agents=group.agents)
        return out.mean[torch.arange(self.num_envs, device=self.device), :, pos]
