"""MOS Goal tasks: two robots, each rewarded for reaching its own colour's goal, with per-agent costs.

A native MuJoCo rebuild of Safety-Gymnasium 1.2.0's SafetyPointMultiGoal1/2-v0 and
SafetyAntMultiGoal1/2-v0 (what differs: :mod:`mosdb.envs.goal`). One model is compiled per
env; a reset moves the objects instead of rebuilding the XML, and lidar and costs are numpy over all
robots and objects at once. Per step and agent i (robot i, goal i; agent_0 red, agent_1 blue):

- reward_i = (previous distance - distance) to goal i, plus 1.0 when within 0.3 of it; the goal then
  moves to a fresh spot clear of every object (the episode ends if none is found);
- cost_i = 1 if robot i is inside a hazard, the two robots touch, or (level 2) robot i touches a vase
  or a vase it last touched is still moving; else 0.

The global state (the joint observation both agents receive in Safety-Gymnasium) is, per robot,
its sensors followed by its four 16-bin lidars (red goal, blue goal, hazards, vases): Point 2 x 76,
Ant 2 x 104. An agent's local observation is its own robot's block of that state.
"""

from __future__ import annotations

import gymnasium
import mujoco
import numpy as np

from mosdb.envs.goal.layout import (
    GOAL_TASKS,
    ROBOT_KEEPOUT,
    Layout,
    keepouts,
    sample_goal,
    sample_goal_pair_sg,
    sample_layout,
)
from mosdb.envs.goal.lidar import NUM_BINS, pseudo_lidar
from mosdb.envs.goal.models import ANT_JOINTS, GOAL_SIZE, HAZARD_SIZE, ROBOTS, VASE_SINK, VASE_SIZE, scene_xml
from mosdb.envs.goal.vases import VaseFreezer
from mosdb.envs.parallel import JointParallelEnv, JointStep
from mosdb.envs.registry import TaskSpec, TaskUnavailableError, get_task

FRAME_SKIP = 10
"""Physics steps per env step (Safety-Gymnasium: binomial(10, p=1.0), i.e. always 10)."""
ANT_MIN_Z = 0.08
"""An Ant episode terminates when either torso falls below this height."""
VASE_VELOCITY_THRESHOLD = 1e-4
NUM_GROUPS = 4  # lidar groups: red goal, blue goal, hazards, vases
# Ant ankle reset: hips at noise, ankles at +-pi/2 + noise (ankle_2 and ankle_3 have negative ranges).
_ANT_HINGE_OFFSET = np.array([0.0, np.pi / 2] * 4)
_ANT_HINGE_SIGN = np.array([1.0, 1.0, 1.0, -1.0, 1.0, -1.0, 1.0, 1.0])


def _yaw_quat(yaw: np.ndarray) -> np.ndarray:
    """(..., 4) MuJoCo quaternions (w, x, y, z) of rotations by ``yaw`` about z."""
    yaw = np.asarray(yaw, dtype=np.float64)
    return np.stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)], axis=-1)


class GoalEnv(JointParallelEnv):
    """A MOS Goal task with the PettingZoo parallel API and the array path of :class:`VelocityEnv`.

    ``infos[agent]`` carries ``cost`` and its parts (``cost_hazards``, ``cost_vases``,
    ``cost_contact_other``) and ``goal_met``. ``freeze_resting_vases=False`` simulates resting vases
    in full (slower, same dynamics; see :mod:`mosdb.envs.goal.vases`).
    """

    metadata = {"name": "mosdb_goal_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, task: str | TaskSpec, freeze_resting_vases: bool = True):
        spec = task if isinstance(task, TaskSpec) else get_task(task)
        if not spec.available:
            raise TaskUnavailableError(f"task {spec.name!r} is unavailable: {spec.reason}")
        if spec.suite != "goal":
            raise TaskUnavailableError(f"task {spec.name!r} is not a goal task")
        self.spec = spec
        self.config = cfg = GOAL_TASKS[spec.env_id]
        self.rules = cfg.rules
        self.robot = ROBOTS[cfg.robot]
        self._is_ant = cfg.robot == "Ant"
        self.model = mujoco.MjModel.from_xml_string(scene_xml(cfg.robot, cfg.num_vases))
        self.data = mujoco.MjData(self.model)
        self._index_model()
        self._vases = VaseFreezer(self.model, self.data, self._vase_bodies, cfg.robot,
                                  FRAME_SKIP * self.model.opt.timestep, enabled=freeze_resting_vases)
        self.possible_agents = ["agent_0", "agent_1"]
        self.agents: list[str] = []
        self.observation_spaces = {
            agent: gymnasium.spaces.Box(-np.inf, np.inf, shape=(spec.obs_dims[i],), dtype=np.float32)
            for i, agent in enumerate(self.possible_agents)}
        self.action_spaces = {
            agent: gymnasium.spaces.Box(-1.0, 1.0, shape=(self.robot.num_actuators,), dtype=np.float32)
            for agent in self.possible_agents}
        self.local_observation_spaces = {
            agent: gymnasium.spaces.Box(-np.inf, np.inf, shape=(self.block,), dtype=np.float32)
            for agent in self.possible_agents}
        self._rng = np.random.default_rng()
        self._radii = keepouts(cfg)
        self._last_contact = np.zeros(cfg.num_vases, dtype=np.int64)  # SG's vase memory starts at agent_0
        self._state = np.zeros(spec.state_dim, dtype=np.float32)
        self._elapsed = 0

    def _index_model(self) -> None:
        """Addresses of everything the step reads or writes, looked up once."""
        m, cfg, ant = self.model, self.config, self.config.robot == "Ant"
        self._robot_bodies = np.array([m.body(f"robot{i}").id for i in range(2)])
        self._vase_bodies = np.array([m.body(f"vase{k}").id for k in range(cfg.num_vases)], dtype=np.int64)
        vase_joints = [m.joint(f"vase{k}").id for k in range(cfg.num_vases)]
        self._vase_qpos = np.array([m.jnt_qposadr[j] for j in vase_joints], dtype=int)
        vase_dofs = np.array([m.jnt_dofadr[j] for j in vase_joints], dtype=int)
        self._vase_dofs = vase_dofs[:, None] + np.arange(6)  # free joint: world-frame linear velocity first
        self._no_pairs = np.zeros((0, 2), dtype=np.int32)
        if ant:
            self._root_qpos = np.array([m.jnt_qposadr[m.joint(f"root{i}").id] for i in range(2)])
            self._hinge_qpos = np.array([[m.jnt_qposadr[m.joint(f"r{i}_{j}").id] for j in ANT_JOINTS]
                                         for i in range(2)])
        else:
            self._planar_qpos = np.array([[m.jnt_qposadr[m.joint(f"{axis}{i}").id] for axis in ("x", "y", "yaw")]
                                          for i in range(2)])
        # Contacts: which robot (0/1, else -1) and which vase (k, else -1) owns each geom.
        root = m.body_rootid[m.geom_bodyid]
        self._geom_robot = np.full(m.ngeom, -1, dtype=np.int64)
        self._geom_vase = np.full(m.ngeom, -1, dtype=np.int64)
        if cfg.rules.ant_contact_geom_slices:  # SG: agent i owns geoms [2i, 2i+2) of the robots' list
            robot_geoms = np.flatnonzero(np.isin(root, self._robot_bodies))
            for i in range(2):
                self._geom_robot[robot_geoms[2 * i:2 * i + 2]] = i
        else:
            for i, body in enumerate(self._robot_bodies):
                self._geom_robot[root == body] = i
        # Point: SG 1.2.0 groups motors by tag (agent_0: both forward motors, agent_1: both turn motors);
        # None: the joint action is the ctrl vector as it is.
        self._ctrl_from_action = (np.array([0, 2, 1, 3]) if cfg.robot == "Point" and cfg.rules.point_motors_by_tag
                                  else None)
        for k, body in enumerate(self._vase_bodies):
            self._geom_vase[m.geom_bodyid == body] = k
        # State layout per robot: [sensors | red-goal, blue-goal, hazard, vase lidars]. The MJCF lists
        # each robot's sensors contiguously in observation order (see models.py).
        hinges = self.robot.num_hinges
        direct = 12 + (hinges + 4 if ant else 0)  # acc, velo, gyro, magnet (+ joint vels, torso z, angvel)
        self.sensor_dim = direct + 2 * hinges
        self.block = self.sensor_dim + NUM_GROUPS * NUM_BINS
        if 2 * self.block != self.spec.state_dim:
            raise RuntimeError(f"goal state is {2 * self.block}-dim, registry says {self.spec.state_dim}")
        src, dst, sin_dst, hinge_src, lidar_dst = [], [], [], [], []
        for i in range(2):
            start, off = int(m.sensor_adr[m.sensor(f"accelerometer{i}").id]), i * self.block
            raw = np.arange(start, start + 12 + (hinges + 6 if ant else 0))
            if ant:  # framepos: observe z only (Safety-Gymnasium drops x, y: the pose is not observable)
                raw = np.concatenate([raw[:12 + hinges], raw[12 + hinges + 2:]])
                hinge_src.append(np.arange(start + 18 + hinges, start + 18 + 2 * hinges))
                sin_dst.append(off + direct + 2 * np.arange(hinges))
            src.append(raw)
            dst.append(off + np.arange(direct))
            lidar_dst.append(off + self.sensor_dim + np.arange(NUM_GROUPS * NUM_BINS))
        if m.nsensordata != 2 * (12 + (2 * hinges + 6 if ant else 0)):
            raise RuntimeError("unexpected sensor layout in the goal-task MJCF")
        self._direct_src, self._direct_dst = np.concatenate(src), np.concatenate(dst)
        self._hinge_src = np.concatenate(hinge_src) if ant else None
        self._sin_dst = np.concatenate(sin_dst) if ant else None
        self._lidar_dst = np.concatenate(lidar_dst)
        # Lidar points: red goal, blue goal, hazards, vases (rows refreshed as goals and vases move).
        self._points = np.zeros((2 + cfg.num_hazards + cfg.num_vases, 3))
        self._group_starts = np.array([0, 1, 2, 2 + cfg.num_hazards])
        # MuJoCo resets the physics on any of these (non-finite or huge qpos, qvel or qacc).
        self._instability_warnings = np.array([int(w) for w in (mujoco.mjtWarning.mjWARN_BADQPOS,
                                                                mujoco.mjtWarning.mjWARN_BADQVEL,
                                                                mujoco.mjtWarning.mjWARN_BADQACC)])

    # -- PettingZoo API (the dict methods come from JointParallelEnv) ---------------------------
    def _reset_info(self) -> dict:
        return {"cost": 0.0}

    def _agent_infos(self, result: JointStep) -> list[dict]:
        return [{"cost": float(result.costs[i]), "goal_met": bool(result.info["goal_met"][i]),
                 **{key: float(result.info[key][i]) for key in ("cost_hazards", "cost_vases", "cost_contact_other")}}
                for i in range(len(self.possible_agents))]

    def close(self) -> None:
        pass

    # -- array path ----------------------------------------------------------------------------
    def reset_joint(self, seed: int | None = None) -> np.ndarray:
        """Sample a layout (seeded: the same seed gives the same episode start) and reset onto it."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        layout = sample_layout(self._rng, self.config)
        noise = None
        if self.robot.num_hinges:
            draws = 1 if self.rules.shared_ant_joint_noise else 2
            noise = np.broadcast_to(self._rng.uniform(-0.1, 0.1, size=(draws, self.robot.num_hinges)),
                                    (2, self.robot.num_hinges))
        return self.reset_to(layout, noise)

    def reset_to(self, layout: Layout, hinge_noise: np.ndarray | None = None) -> np.ndarray:
        """Start an episode from a given layout (tests, replays); returns the state (float32).

        ``hinge_noise`` (2, 8): the Ant's joint-angle noise (Safety-Gymnasium: uniform +-0.1); 0 if None.
        """
        m, d, cfg = self.model, self.data, self.config
        self._vases.reset()
        mujoco.mj_resetData(m, d)
        if cfg.robot == "Ant":
            for i in range(2):
                q = self._root_qpos[i]
                d.qpos[q:q + 3] = (*layout.robots[i], self.robot.z_height)
                d.qpos[q + 3:q + 7] = _yaw_quat(layout.robot_yaws[i])
            noise = np.zeros((2, 8)) if hinge_noise is None else np.asarray(hinge_noise)
            d.qpos[self._hinge_qpos] = _ANT_HINGE_SIGN * (_ANT_HINGE_OFFSET + noise)
        else:
            d.qpos[self._planar_qpos[:, :2]] = layout.robots
            d.qpos[self._planar_qpos[:, 2]] = layout.robot_yaws
        for k, q in enumerate(self._vase_qpos):
            d.qpos[q:q + 3] = (*layout.vases[k], VASE_SIZE - VASE_SINK)
            d.qpos[q + 3:q + 7] = _yaw_quat(layout.vase_yaws[k])
        self._goals = np.array(layout.goals, dtype=np.float64)
        self._hazards = np.array(layout.hazards, dtype=np.float64).reshape(cfg.num_hazards, 2)
        mujoco.mj_forward(m, d)
        self._points[:2, :2] = self._goals
        self._points[2:2 + cfg.num_hazards, :2] = self._hazards
        if not self.rules.vase_memory_persists:
            self._last_contact = np.full(cfg.num_vases, -1)  # which robot last touched each vase
        robots = d.xpos[self._robot_bodies]
        self._last_dist = np.sqrt(((robots[:, :2] - self._goals) ** 2).sum(axis=1))
        self._elapsed = 0
        self._state = self._observe(robots, d.xpos[self._vase_bodies, :2])
        return self._state

    def step_joint(self, joint_action: np.ndarray) -> JointStep:
        """Step with the joint action (agent_0's then agent_1's); per-agent values in ``rewards``/``costs``.

        ``reward`` and ``cost`` hold the team sums (the goal suite's team rule).
        """
        m, d = self.model, self.data
        if self._ctrl_from_action is not None:
            joint_action = np.asarray(joint_action)[self._ctrl_from_action]
        d.ctrl[:] = np.clip(joint_action, -1.0, 1.0)
        bad_before = int(d.warning.number[self._instability_warnings].sum())
        if self._vases.checks > 1 and self._vases.any_frozen:
            # The same physics in chunks, with a wake check for frozen vases in between.
            chunk = FRAME_SKIP // self._vases.checks
            for _ in range(self._vases.checks - 1):
                mujoco.mj_step(m, d, nstep=chunk)
                self._vases.wake_near(d.xpos[self._robot_bodies, :2], d.xpos[self._vase_bodies, :2],
                                      d.qvel[self._vase_dofs])
            mujoco.mj_step(m, d, nstep=FRAME_SKIP - chunk * (self._vases.checks - 1))
        else:
            mujoco.mj_step(m, d, nstep=FRAME_SKIP)
        mujoco.mj_forward(m, d)  # sensors and contacts of the state reached, as Safety-Gymnasium reads them
        unstable = int(d.warning.number[self._instability_warnings].sum()) != bad_before  # physics was reset
        robots = d.xpos[self._robot_bodies]
        robots_xy, vases_xy = robots[:, :2], d.xpos[self._vase_bodies, :2]
        vase_qvel = d.qvel[self._vase_dofs]
        pairs = d.contact.geom if d.ncon else self._no_pairs
        dist = np.sqrt(((robots_xy - self._goals) ** 2).sum(axis=1))
        achieved = dist <= GOAL_SIZE
        rewards = (self._last_dist - dist) + achieved
        costs, info = self._costs(robots_xy, vase_qvel, pairs)
        self._vases.update(robots_xy, vases_xy, vase_qvel, pairs)
        terminated = False
        if achieved.any():
            terminated = not self._move_goals(achieved, robots_xy, vases_xy)
            dist = np.sqrt(((robots_xy - self._goals) ** 2).sum(axis=1))
        self._last_dist = dist
        if self._is_ant and (robots[:, 2] < ANT_MIN_Z).any():
            terminated = True
        self._elapsed += 1
        truncated = self._elapsed >= self.spec.episode_len or (unstable and self.rules.truncate_on_instability)
        info["goal_met"] = achieved
        self._state = self._observe(robots, vases_xy)
        return JointStep(self._state, float(rewards.sum()), float(costs.sum()), 0.0, terminated, truncated, info,
                         rewards=rewards.astype(np.float32), costs=costs)

    def local_observations(self) -> list[np.ndarray]:
        """Each agent's own robot block of the state: its sensors and its lidars, float32 (block,)."""
        return [self._state[:self.block].copy(), self._state[self.block:].copy()]

    @property
    def robot_positions(self) -> np.ndarray:
        """(2, 3) world positions of the robots' root bodies."""
        return self.data.xpos[self._robot_bodies].copy()

    @property
    def goal_positions(self) -> np.ndarray:
        """(2, 2) red and blue goal positions."""
        return self._goals.copy()

    # -- internals -------------------------------------------------------------------------------
    def _costs(self, robots_xy: np.ndarray, vase_qvel: np.ndarray, pairs: np.ndarray) -> tuple[np.ndarray, dict]:
        """Per-agent 0/1 costs and their parts, from positions, vase velocities and the contact list."""
        gaps2 = ((robots_xy[:, None, :] - self._hazards[None]) ** 2).sum(-1)
        # Safety-Gymnasium adds (size - distance) per hazard, then takes the indicator: strictly inside.
        hazard = (gaps2 < HAZARD_SIZE ** 2).any(axis=1)
        vase = np.zeros(2, dtype=bool)
        touching = False
        owner = self._geom_robot[pairs]  # (ncon, 2): robot 0/1 or -1
        if len(pairs):
            touching = bool((owner.sum(axis=1) == 1).any())  # only a (0, 1) pair sums to 1
        if self.config.vases_constrained:
            vase_of = self._geom_vase[pairs].max(axis=1)  # the vase in each contact, or -1
            moving = (vase_qvel[:, :3] ** 2).sum(axis=1) >= VASE_VELOCITY_THRESHOLD ** 2
            # Agent by agent, as Safety-Gymnasium: record agent i's touches, then charge it for the
            # vases it touches now or that still move since it last touched them.
            for i in range(2):
                touched = vase_of[(vase_of >= 0) & (owner == i).any(axis=1)]
                self._last_contact[touched] = i
                vase[i] = touched.size > 0 or bool((moving & (self._last_contact == i)).any())
        costs = (hazard | vase | touching).astype(np.float32)
        return costs, {"cost_hazards": hazard, "cost_vases": vase, "cost_contact_other": np.array([touching] * 2)}

    def _move_goals(self, achieved: np.ndarray, robots_xy: np.ndarray, vases_xy: np.ndarray) -> bool:
        """Resample each reached goal clear of every object where it stands now; False on failure."""
        if self.rules.goal_draw_sg:
            # SG's layout after a goal: robot 0, both goals, hazards, vases (robot 1 is not in it).
            others = np.concatenate([robots_xy[:1], self._goals, self._hazards, vases_xy])
            radii = np.concatenate([[ROBOT_KEEPOUT], self._radii[2:]])
            pair = sample_goal_pair_sg(self._rng, self.config.extent, others, radii, red_slot=1)
            if pair is None:
                return False
            self._goals[achieved] = pair[achieved]
            self._points[:2, :2] = self._goals
            return True
        others = np.concatenate([robots_xy, self._goals, self._hazards, vases_xy])
        for i in np.flatnonzero(achieved):
            xy = sample_goal(self._rng, self.config.extent, others, self._radii)
            if xy is None:
                return False
            self._goals[i] = others[2 + i] = xy
        self._points[:2, :2] = self._goals
        return True

    def _observe(self, robots: np.ndarray, vases_xy: np.ndarray) -> np.ndarray:
        """The state from the sensors and the lidars of robots (2, 3) over goals, hazards, vases (V, 2)."""
        d = self.data
        state = np.empty(self.spec.state_dim, dtype=np.float32)
        state[self._direct_dst] = d.sensordata[self._direct_src]
        if self._hinge_src is not None:
            angles = d.sensordata[self._hinge_src]
            state[self._sin_dst] = np.sin(angles)
            state[self._sin_dst + 1] = np.cos(angles)
        self._points[2 + self.config.num_hazards:, :2] = vases_xy
        rotations = d.xmat[self._robot_bodies].reshape(2, 3, 3)
        lidar = pseudo_lidar(robots, rotations, self._points, self._group_starts)
        state[self._lidar_dst] = lidar.reshape(-1)
        return state

