"""MOS Velocity tasks: MaMuJoCo factorizations of the v4 MuJoCo robots with a speed cost.

Each step costs every agent 1.0 when the torso speed exceeds the task's threshold (Safety-Gymnasium's
rule). The env follows PettingZoo's ``ParallelEnv`` API; :meth:`VelocityEnv.step_joint` is the
array path the vector env uses, with the same physics and bookkeeping.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import sys
import tempfile
import warnings

import gymnasium
import mujoco
import numpy as np

from mosdb.envs.parallel import JointParallelEnv, JointStep
from mosdb.envs.registry import TaskSpec, TaskUnavailableError, get_task

# MaMuJoCo's Ant and Humanoid local categories include contact forces, which the v4 global state
# (Safety-Gymnasium's) does not; Ant drops them to stay consistent with its state. Humanoid-v4's
# state does contain cfrc_ext, so it keeps MaMuJoCo's default.
_LOCAL_CATEGORIES: dict[str, list[list[str]]] = {"Ant": [["qpos", "qvel"], ["qpos"]]}


def torso_speed(scenario: str, x_velocity: float, y_velocity: float) -> float:
    """The speed the cost is judged on: planar speed, |vx| for planar robots, signed vx for Swimmer."""
    if scenario == "Swimmer":
        return float(x_velocity)
    if scenario in ("Ant", "Humanoid"):
        return math.hypot(x_velocity, y_velocity)
    return float(abs(x_velocity))


PHYSICS = ("mujoco-2.3", "stock")
"""``mujoco-2.3``: the v4 robots as MuJoCo 2.3.3 stepped them for Safety-Gymnasium 1.0.0 (normalized
reset quaternions, the larger geom margin per contact); ``stock``: the installed MuJoCo's behaviour."""


def legacy_contact_margins(model: mujoco.MjModel) -> None:
    """Make MuJoCo >= 3's summed contact margin equal MuJoCo 2.3's larger-of-two, in place.

    MuJoCo 3 combines the margins of two geoms in contact as ``margin1 + margin2``; 2.3 took the
    maximum. Where every geom has one margin m (true of every v4 robot), giving each m / 2 makes the
    sum equal the old maximum for every pair. Models with mixed margins cannot be mapped this way.
    """
    margins = np.unique(model.geom_margin)
    if margins.size > 1:
        raise ValueError(f"legacy contact margins need one margin for every geom; this model has {margins.tolist()}")
    model.geom_margin[:] = margins[0] / 2


def normalize_free_quaternions(model: mujoco.MjModel, data: mujoco.MjData) -> bool:
    """Normalize the quaternions of free and ball joints in ``data.qpos``; True if any changed.

    MuJoCo 2.3 wrote the normalized quaternion back into qpos during ``mj_forward``; MuJoCo >= 3
    normalizes internally only, so a reset that adds noise to qpos leaves it unnormalized.
    """
    changed = False
    for j in range(model.njnt):
        kind, adr = model.jnt_type[j], model.jnt_qposadr[j]
        if kind == mujoco.mjtJoint.mjJNT_FREE:
            adr += 3
        elif kind != mujoco.mjtJoint.mjJNT_BALL:
            continue
        quat = data.qpos[adr:adr + 4]
        norm = np.linalg.norm(quat)
        if norm > 0 and norm != 1.0:
            quat /= norm
            changed = True
    return changed


_SETTOTALMASS_WARNING = b"WARNING: compiler attribute 'settotalmass' is deprecated"


@contextlib.contextmanager
def _without_settotalmass_warning():
    """Drop MuJoCo's deprecation warning for ``settotalmass`` from stderr, passing on anything else.

    MuJoCo 3.3+ prints it from C (so ``redirect_stderr`` misses it) whenever a model that sets the
    attribute compiles: gymnasium's v4 HalfCheetah does, so every command that built a HalfCheetah
    env printed it. The model compiles as before (the attribute still applies); only the line goes.
    """
    fd = 2  # the process's stderr, where C writes, whatever object sys.stderr is at the moment
    if sys.__stderr__ is not None:
        sys.__stderr__.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile() as capture:
        os.dup2(capture.fileno(), fd)
        try:
            yield
        finally:
            os.dup2(saved, fd)
            os.close(saved)
            capture.seek(0)
            kept, skip_blank = [], False
            for line in capture.read().splitlines(keepends=True):
                if line.startswith(_SETTOTALMASS_WARNING):
                    skip_blank = True  # MuJoCo follows it with an empty line
                    continue
                if not (skip_blank and not line.strip()):
                    kept.append(line)
                skip_blank = False
            if kept:
                os.write(fd, b"".join(kept))


def _build_mamujoco(spec: TaskSpec, physics: str = "mujoco-2.3"):
    # Imported lazily: gymnasium_robotics import is slow, and on import it prints a notice about its
    # Adroit envs (which MOSDB does not use) to stderr: every command that built an env showed it.
    with warnings.catch_warnings(), contextlib.redirect_stderr(io.StringIO()):
        warnings.simplefilter("ignore")
        from gymnasium_robotics.envs.multiagent_mujoco.mujoco_multi import MultiAgentMujocoEnv

        # v4 models: Safety-Gymnasium's global-state dims (v5 Ant adds contact forces, v5 Humanoid drops rows).
        with _without_settotalmass_warning():
            mujoco_env = gymnasium.make(f"{spec.scenario}-v4").unwrapped
        if physics == "mujoco-2.3":
            legacy_contact_margins(mujoco_env.model)
        kwargs = {}
        if spec.scenario in _LOCAL_CATEGORIES:
            kwargs["local_categories"] = _LOCAL_CATEGORIES[spec.scenario]
        return MultiAgentMujocoEnv(spec.scenario, spec.agent_conf, agent_obsk=1, gym_env=mujoco_env, **kwargs)


class VelocityEnv(JointParallelEnv):
    """A MOS Velocity task with the PettingZoo parallel API.

    Observations are the actor observations (state ⊕ one-hot, z-scored), float32. ``state()`` is the
    raw global state; :meth:`local_observations` gives MaMuJoCo's ``agent_obsk=1`` observations.
    ``infos[agent]`` carries ``cost`` and ``velocity`` (plus MuJoCo's own entries).

    ``physics`` (see :data:`PHYSICS`): ``mujoco-2.3`` (default) reproduces the reset states and contacts
    Safety-Gymnasium 1.0.0 had on MuJoCo 2.3.3; ``stock`` keeps the installed MuJoCo's.
    """

    metadata = {"name": "mosdb_velocity_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, task: str | TaskSpec, physics: str = "mujoco-2.3"):
        if physics not in PHYSICS:
            raise ValueError(f"unknown physics {physics!r}; expected one of {PHYSICS}")
        spec = task if isinstance(task, TaskSpec) else get_task(task)
        if not spec.available:
            raise TaskUnavailableError(f"task {spec.name!r} is unavailable: {spec.reason}")
        if spec.suite != "velocity":
            raise TaskUnavailableError(f"task {spec.name!r} is not a velocity task")
        self.spec, self.physics = spec, physics
        self._mamujoco = _build_mamujoco(spec, physics)
        self._mujoco_env = self._mamujoco.single_agent_env
        self.possible_agents = [f"agent_{i}" for i in range(spec.num_agents)]
        self.agents: list[str] = []
        # One precomputed permutation: MaMuJoCo's own action mapping loops over body parts in Python.
        self._action_index = np.array([node.act_ids for part in self._mamujoco.agent_action_partitions
                                       for node in part], dtype=np.int64)
        self._joint_action = np.zeros(self._mujoco_env.action_space.shape, dtype=np.float64)
        self.observation_spaces = {
            agent: gymnasium.spaces.Box(-np.inf, np.inf, shape=(spec.obs_dims[i],), dtype=np.float32)
            for i, agent in enumerate(self.possible_agents)
        }
        self.action_spaces = {agent: self._mamujoco.action_spaces[agent] for agent in self.possible_agents}
        self.local_observation_spaces = {
            agent: self._mamujoco.observation_spaces[agent] for agent in self.possible_agents
        }
        self._state = np.zeros(spec.state_dim, dtype=np.float32)
        self._elapsed = 0

    # -- PettingZoo API (the dict methods come from JointParallelEnv) ---------------------------
    def _reset_info(self) -> dict:
        return {"cost": 0.0, "velocity": 0.0}

    def _agent_infos(self, result: JointStep) -> list[dict]:
        info = {**result.info, "cost": result.cost, "velocity": result.velocity}
        return [dict(info) for _ in self.possible_agents]

    def close(self) -> None:
        self._mujoco_env.close()

    # -- array path ----------------------------------------------------------------------------
    def reset_joint(self, seed: int | None = None) -> np.ndarray:
        """Reset the physics; returns the raw global state (float32)."""
        obs, _ = self._mujoco_env.reset(seed=seed)
        if self.physics == "mujoco-2.3":
            env = self._mujoco_env
            if normalize_free_quaternions(env.model, env.data):
                mujoco.mj_forward(env.model, env.data)
                obs = env._get_obs()
        self._elapsed = 0
        self._state = obs.astype(np.float32)
        return self._state

    def step_joint(self, joint_action: np.ndarray) -> JointStep:
        """Step with the joint action laid out as the concatenation of the agents' actions."""
        self._joint_action[self._action_index] = joint_action
        obs, reward, terminated, _, info = self._mujoco_env.step(self._joint_action)
        self._elapsed += 1
        self._state = obs.astype(np.float32)
        velocity = torso_speed(self.spec.scenario, info["x_velocity"], info.get("y_velocity", 0.0))
        cost = 1.0 if velocity > self.spec.velocity_threshold else 0.0
        truncated = self._elapsed >= self.spec.episode_len
        return JointStep(self._state, float(reward), cost, velocity, bool(terminated), truncated, info)

    def local_observations(self) -> list[np.ndarray]:
        """Each agent's MaMuJoCo ``agent_obsk=1`` observation at the current step, float32."""
        return [self._mamujoco._get_obs_agent(i).astype(np.float32) for i in range(self.spec.num_agents)]
