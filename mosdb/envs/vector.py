"""N copies of one task stepped in-process: numpy arrays in, numpy arrays out, auto-reset.

Each copy draws its episode reset seeds from its own generator (seeded by ``(seed, index)``), so
every episode is reproducible from the seed it was reset with, and copy j of a vector behaves
exactly like a single env (:class:`VelocityEnv`, or ``GoalEnv`` for goal tasks) reset with the same
seeds. Goal tasks report per-agent rewards and costs (``JointStep.rewards``/``costs``) and velocity 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mosdb.envs.observation import actor_observations
from mosdb.envs.registry import TaskSpec, get_task
from mosdb.envs.velocity import VelocityEnv


def episode_seed_stream(seed: int, index: int) -> np.random.Generator:
    """The generator copy ``index`` of a vector seeded with ``seed`` draws its reset seeds from."""
    return np.random.default_rng([seed, index])


def next_episode_seed(stream: np.random.Generator) -> int:
    return int(stream.integers(0, 2**31 - 1))


@dataclass
class VectorStep:
    """One step of all copies. Shapes use N copies, n agents."""

    observations: np.ndarray
    """(N, n, obs_dim) actor observations for the next action (after auto-reset where done)."""
    states: np.ndarray
    """(N, state_dim) raw global states matching ``observations``."""
    rewards: np.ndarray
    """(N, n) per-agent rewards of the step."""
    costs: np.ndarray
    """(N, n) per-agent costs of the step."""
    velocities: np.ndarray
    """(N,) torso speed the cost was judged on."""
    terminated: np.ndarray
    """(N,) bool."""
    truncated: np.ndarray
    """(N,) bool."""
    final_states: np.ndarray
    """(N, state_dim) the state the step reached, before any auto-reset (equal to ``states`` where not done)."""
    local_observations: list[np.ndarray] | None = None
    """Per agent (N, local_dim_i), matching ``observations``; None when not requested."""
    final_local_observations: list[np.ndarray] | None = None
    """Per agent (N, local_dim_i) before any auto-reset."""
    reset_seeds: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """(N,) the reset seed of the episode each copy is in now."""

    @property
    def done(self) -> np.ndarray:
        return self.terminated | self.truncated


class VectorVelocityEnv:
    """N in-process copies of a MOS Velocity task with auto-reset.

    Actions are either per agent, padded to the largest action dim, shape (N, n, max_action_dim),
    or joint, shape (N, sum of action dims).
    """

    def __init__(self, task: str | TaskSpec, num_envs: int, seed: int = 0, local_observations: bool = True,
                 physics: str = "mujoco-2.3"):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.spec = task if isinstance(task, TaskSpec) else get_task(task)
        self.num_envs = num_envs
        if self.spec.suite == "goal":
            from mosdb.envs.goal.env import GoalEnv

            self.envs = [GoalEnv(self.spec) for _ in range(num_envs)]
        else:
            self.envs = [VelocityEnv(self.spec, physics=physics) for _ in range(num_envs)]
        self.with_local_observations = local_observations
        self.action_dims = self.spec.action_dims
        self.action_offsets = np.concatenate([[0], np.cumsum(self.action_dims)]).astype(int)
        self.max_action_dim = max(self.action_dims)
        space = self.envs[0].action_space("agent_0")
        self.action_low, self.action_high = float(space.low[0]), float(space.high[0])
        self._seed_streams = [episode_seed_stream(seed, j) for j in range(num_envs)]
        self._reset_seeds = np.zeros(num_envs, dtype=np.int64)
        self._states = np.zeros((num_envs, self.spec.state_dim), dtype=np.float32)

    def reset(self) -> tuple[np.ndarray, dict]:
        """Reset every copy with the next seed of its stream; returns (observations, info)."""
        for j, env in enumerate(self.envs):
            self._reset_seeds[j] = next_episode_seed(self._seed_streams[j])
            self._states[j] = env.reset_joint(int(self._reset_seeds[j]))
        info = {"states": self._states.copy(), "reset_seeds": self._reset_seeds.copy()}
        if self.with_local_observations:
            info["local_observations"] = self._local_observations()
        return actor_observations(self._states, self.spec.num_agents), info

    def seed_state(self) -> dict:
        """Each copy's reset-seed stream position and current episode seed (picklable; for resume)."""
        return {"streams": [s.bit_generator.state for s in self._seed_streams],
                "reset_seeds": [int(v) for v in self._reset_seeds]}

    def reset_from(self, seed_state: dict, replay: np.ndarray) -> tuple[np.ndarray, dict]:
        """Reset every copy from a :meth:`seed_state`, as :meth:`reset` does.

        Copy j restarts the episode it was in with that episode's seed where ``replay[j]`` (used when
        the episode had taken no step yet, so the run continues exactly), else it starts the next
        episode of its stream.
        """
        for j, env in enumerate(self.envs):
            self._seed_streams[j].bit_generator.state = seed_state["streams"][j]
            seed = seed_state["reset_seeds"][j] if replay[j] else next_episode_seed(self._seed_streams[j])
            self._reset_seeds[j] = seed
            self._states[j] = env.reset_joint(int(seed))
        info = {"states": self._states.copy(), "reset_seeds": self._reset_seeds.copy()}
        if self.with_local_observations:
            info["local_observations"] = self._local_observations()
        return actor_observations(self._states, self.spec.num_agents), info

    def joint_actions(self, actions: np.ndarray) -> np.ndarray:
        """(N, n, max_action_dim) padded per-agent actions -> (N, sum of action dims) joint actions."""
        actions = np.asarray(actions)
        if actions.ndim == 2:
            return actions
        return np.concatenate([actions[:, i, :d] for i, d in enumerate(self.action_dims)], axis=1)

    def step(self, actions: np.ndarray) -> VectorStep:
        joint = self.joint_actions(actions).astype(np.float64)
        expected = int(self.action_offsets[-1])
        if joint.shape != (self.num_envs, expected):
            raise ValueError(f"actions of shape {np.shape(actions)} do not fit {self.num_envs} envs: expected "
                             f"({self.num_envs}, {self.spec.num_agents}, {self.max_action_dim}) or "
                             f"({self.num_envs}, {expected})")
        n, num_agents = self.num_envs, self.spec.num_agents
        rewards = np.zeros((n, num_agents), dtype=np.float32)
        costs = np.zeros((n, num_agents), dtype=np.float32)
        velocities = np.zeros(n, dtype=np.float32)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        final_states = np.zeros_like(self._states)
        final_local = [] if self.with_local_observations else None
        for j, env in enumerate(self.envs):
            result = env.step_joint(joint[j])
            rewards[j] = result.reward if result.rewards is None else result.rewards
            costs[j] = result.cost if result.costs is None else result.costs
            velocities[j] = result.velocity
            terminated[j], truncated[j] = result.terminated, result.truncated
            final_states[j] = result.state
            if final_local is not None:
                final_local.append(env.local_observations())
            if result.terminated or result.truncated:
                self._reset_seeds[j] = next_episode_seed(self._seed_streams[j])
                self._states[j] = env.reset_joint(int(self._reset_seeds[j]))
            else:
                self._states[j] = result.state
        step = VectorStep(
            observations=actor_observations(self._states, num_agents), states=self._states.copy(),
            rewards=rewards, costs=costs, velocities=velocities, terminated=terminated, truncated=truncated,
            final_states=final_states, reset_seeds=self._reset_seeds.copy())
        if final_local is not None:
            step.final_local_observations = [np.stack([row[i] for row in final_local]) for i in range(num_agents)]
            done = step.done
            if done.any():
                step.local_observations = self._local_observations()
            else:
                step.local_observations = [a.copy() for a in step.final_local_observations]
        return step

    def _local_observations(self) -> list[np.ndarray]:
        rows = [env.local_observations() for env in self.envs]
        return [np.stack([row[i] for row in rows]) for i in range(self.spec.num_agents)]

    def close(self) -> None:
        for env in self.envs:
            env.close()
