"""What every centralized baseline shares: the joint observation, batches as tensors, state dicts, acting.

CTCE: the baselines see the joint observation and the joint action. The joint observation is, by
default, the agents' actor observations concatenated ('joint', n * (S + n) wide: what the paper's
Table 4 parameter counts imply), built from the global state with :func:`mosdb.envs.actor_observations`
so that training data and environment states map to it identically; 'state' feeds the raw global
state instead. Policies take global states (N, S), as the vector env reports them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from mosdb.envs.observation import joint_observation

OBSERVATIONS = ("joint", "state")


@dataclass
class TransitionConfig:
    """Fields every transition-based baseline has (the algorithm configs extend this)."""

    seed: int = 0
    """Seed of weights, sampling and noise."""
    update_steps: int = 100_000
    """Gradient steps (paper: 1e5 for every method)."""
    batch_size: int = 64
    """Transitions per batch (paper A.2; OSRL: 512)."""
    observation: str = "joint"
    """Model input: 'joint' = agents' actor observations concatenated, 'state' = global state."""
    cost_limit: float = 25.0
    """Episode cost threshold kappa (the paper's c = 25)."""
    reward_scale: float = 0.1
    """Rewards are multiplied by this in training (OSRL; BC: 1)."""
    cost_scale: float = 1.0
    """Costs are multiplied by this in training."""
    episode_len: int = 0
    """Horizon T of the per-step cost threshold; 0: the task's episode length."""


def observation_dim(spec, mode: str) -> int:
    """Width of the model input for a task: sum of actor-observation dims ('joint') or S ('state')."""
    if mode not in OBSERVATIONS:
        raise ValueError(f"unknown observation {mode!r}; expected one of {OBSERVATIONS}")
    return int(sum(spec.obs_dims)) if mode == "joint" else int(spec.state_dim)


def joint_observations(states: np.ndarray, spec, mode: str = "joint") -> np.ndarray:
    """Global states (..., S) -> model inputs (..., observation_dim) float32."""
    if mode == "state":
        return np.asarray(states, dtype=np.float32)
    return joint_observation(states, spec.num_agents)


def qc_threshold(cost_limit: float, gamma: float, episode_len: int) -> float:
    """OSRL's per-step cost target of Q-based methods: kappa (1 - gamma^T) / ((1 - gamma) T)."""
    return cost_limit * (1 - gamma**episode_len) / (1 - gamma) / episode_len


def to_tensors(batch: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    """Numpy batch -> tensors without copies where the array allows (floats float32)."""
    out = {}
    for key, value in batch.items():
        value = np.ascontiguousarray(value)
        if value.dtype == np.float64:
            value = value.astype(np.float32)
        out[key] = torch.from_numpy(value)
    return out


class TransitionBatches:
    """Transition batches for one baseline: uniform over the steps of the chosen episodes.

    Adds to the sampler's batch ``is_init`` (the step is an episode's first) and scales rewards and
    costs; ``dones`` are terminal flags only (a time-limit truncation still bootstraps).
    """

    def __init__(self, view, spec, batch_size: int, observation: str, reward_scale: float, cost_scale: float,
                 episodes: np.ndarray | None = None):
        from mosdb.data import TransitionSampler

        self.view, self.spec, self.batch_size = view, spec, batch_size
        self.observation, self.reward_scale, self.cost_scale = observation, reward_scale, cost_scale
        self.sampler = TransitionSampler(view, batch_size)
        self.steps = None if episodes is None else np.flatnonzero(np.isin(view.step_episode, episodes))
        if self.steps is not None and self.steps.size == 0:
            raise ValueError("no episode was selected to train on")
        self.init_proportion = view.num_episodes / view.num_steps if episodes is None \
            else len(episodes) / self.steps.size

    def sample(self, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        v = self.view
        if self.steps is None:
            steps = rng.integers(0, v.num_steps, size=self.batch_size)
        else:
            steps = self.steps[rng.integers(0, self.steps.size, size=self.batch_size)]
        b = self.sampler.transitions(steps)
        b["observations"] = joint_observations(b["observations"], self.spec, self.observation)
        b["next_observations"] = joint_observations(b["next_observations"], self.spec, self.observation)
        b["rewards"] = b["rewards"] * self.reward_scale
        b["costs"] = b["costs"] * self.cost_scale
        b["dones"] = b["dones"].astype(np.float32)
        b["is_init"] = (steps == v.episode_starts[v.step_episode[steps]]).astype(np.float32)
        return to_tensors(b)


class CentralizedAlgorithm:
    """Base of the baselines: holds config, task, modules and optimizers; saves and restores them.

    Subclasses set ``name``, fill ``self.modules`` / ``self.optimizers`` (and ``self.batches`` for the
    default ``sample``), and implement ``update`` and ``policy``; extra state (controllers, dual variables) goes through
    ``extra_state`` / ``load_extra_state``.
    """

    name = "base"

    def __init__(self, config, spec):
        self.config, self.spec = config, spec
        self.num_updates = 0
        self.device = torch.device("cpu")
        self.modules: dict[str, torch.nn.Module] = {}
        self.optimizers: dict[str, torch.optim.Optimizer] = {}

    def to(self, device) -> CentralizedAlgorithm:
        """Move the modules and every tensor attribute (dual variables, statistics) to ``device``;
        call before the first update (optimizer state is not moved)."""
        from mosdb.offline.device import move_tensors

        self.device = torch.device(device)
        move_tensors(self, self.device, self.optimizers, modules=self.modules.values())
        return self

    def sample(self, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        return self.batches.sample(rng)

    def actor_policy(self, act_fn, seed: int = 0) -> ActorPolicy:
        """An :class:`ActorPolicy` acting with ``act_fn`` on this algorithm's device."""
        return ActorPolicy(self.spec, self.config.observation, act_fn, seed=seed, device=self.device)

    def _step(self, name: str, loss: torch.Tensor) -> None:
        """One optimizer step of ``self.optimizers[name]`` on ``loss``."""
        self.optimizers[name].zero_grad(set_to_none=True)
        loss.backward()
        self.optimizers[name].step()

    def extra_state(self) -> dict:
        return {}

    def load_extra_state(self, state: dict) -> None:
        pass

    def state_dict(self) -> dict:
        return {"num_updates": self.num_updates,
                "modules": {k: m.state_dict() for k, m in self.modules.items()},
                "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
                "extra": self.extra_state()}

    def load_state_dict(self, state: dict) -> None:
        self.num_updates = int(state["num_updates"])
        for k, m in self.modules.items():
            m.load_state_dict(state["modules"][k])
        for k, o in self.optimizers.items():
            o.load_state_dict(state["optimizers"][k])
        self.load_extra_state(state["extra"])


class ActorPolicy:
    """Acting for the MLP baselines: global states (N, S) -> joint actions (N, A) via ``act_fn``.

    ``act_fn`` maps a float tensor (N, observation_dim) to actions in [-1, 1]; it runs under
    ``no_grad``. ``generator`` (re-seeded by ``reset``) feeds stochastic acting (BCQ-Lag).
    """

    view = "centralized"

    def __init__(self, spec, observation: str, act_fn, seed: int = 0, device="cpu"):
        self.spec, self.observation, self.act_fn, self.seed = spec, observation, act_fn, seed
        self.device = torch.device(device)
        self.generator = torch.Generator().manual_seed(seed)  # on the CPU: the same noise on every device

    def reset(self, num_envs: int) -> None:
        self.generator.manual_seed(self.seed)

    @torch.no_grad()
    def act(self, states: np.ndarray) -> np.ndarray:
        obs = torch.from_numpy(joint_observations(states, self.spec, self.observation)).to(self.device)
        return self.act_fn(obs, self.generator).cpu().numpy()

    def observe(self, rewards: np.ndarray, costs: np.ndarray, done: np.ndarray) -> None:
        pass


def item(x) -> float:
    """A loss or statistic as a Python float (tensors are detached first)."""
    return float(x.detach()) if isinstance(x, torch.Tensor) else float(x)
