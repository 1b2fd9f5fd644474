"""The MOSDB tasks: one record per task, the single source of every name, dim and threshold.

The paper's 18 tasks keep its short names (Table 13); ``env_id`` is the Safety-Gymnasium id. The 8 MOS
Velocity and 4 MOS Goal tasks can be built; the Isaac Gym ones are listed with the reason they
cannot. The 4 goal tasks under the paper's names behave as Safety-Gymnasium 1.2.0's, quirks included;
each also has a repaired version, ``<name>-v1`` (``Safety...MultiGoal<level>-v1``), as Gymnasium bumps
an id when behaviour changes (what differs: :class:`mosdb.envs.goal.layout.GoalRules`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass


class UnknownTaskError(KeyError):
    """Raised for a task name that is neither a short name nor a full id."""

    def __str__(self) -> str:  # KeyError quotes its message; a user wants plain text
        return str(self.args[0])


class TaskUnavailableError(RuntimeError):
    """Raised when building a task that is registered but cannot run here."""


@dataclass(frozen=True)
class TaskSpec:
    """Everything MOSDB needs to know about a task before building it."""

    name: str
    """Short name as in the paper, e.g. ``2x4Ant``."""
    env_id: str
    """Safety-Gymnasium id, e.g. ``Safety2x4AntVelocity-v0``."""
    suite: str
    """``velocity``, ``goal`` or ``isaac``."""
    num_agents: int
    obs_dims: tuple[int, ...]
    """Actor observation dim per agent (global state + one-hot id)."""
    action_dims: tuple[int, ...]
    episode_len: int
    velocity_threshold: float | None
    """Torso speed (m/s) above which a step costs 1; None for non-velocity tasks."""
    available: bool
    reason: str
    """Why the task is unavailable; empty when available."""
    max_return: float
    """The paper's maximum return of the task (Table 13), used for normalized scores."""
    scenario: str = ""
    """MaMuJoCo scenario (velocity tasks) or robot (goal tasks: ``Point``, ``Ant``)."""
    agent_conf: str = ""
    """MaMuJoCo agent factorization (velocity tasks only)."""
    state_dim: int = 0
    """Dim of the raw global state (velocity: the single-agent v4 observation; goal: the joint observation)."""
    in_paper: bool = True
    """One of the paper's 18 tasks (False: a repaired version MOSDB adds, e.g. ``Multi-Point1-v1``)."""

    def record(self) -> dict:
        """The fields of the ``mosdb tasks --json`` contract, JSON-ready."""
        full = asdict(self)
        keys = ("name", "env_id", "suite", "num_agents", "obs_dims", "action_dims", "episode_len",
                "velocity_threshold", "available", "reason")
        out = {key: full[key] for key in keys}
        out["obs_dims"] = list(self.obs_dims)
        out["action_dims"] = list(self.action_dims)
        return out


_ISAAC_REASON = ("MOS Isaac Gym tasks need NVIDIA Isaac Gym, which no package registry serves "
                 "(it is a manual download under NVIDIA's licence).")


def _velocity(name, env_id, scenario, conf, state_dim, action_dims, threshold, max_return) -> TaskSpec:
    n = len(action_dims)
    return TaskSpec(name=name, env_id=env_id, suite="velocity", num_agents=n,
                    obs_dims=tuple([state_dim + n] * n), action_dims=tuple(action_dims),
                    episode_len=1000, velocity_threshold=threshold, available=True, reason="",
                    max_return=max_return, scenario=scenario, agent_conf=conf, state_dim=state_dim)


def _goal(name, env_id, robot, state_dim, action_dim, max_return, in_paper=True) -> TaskSpec:
    # Both agents see the joint observation (both robots' sensors and lidars) plus a one-hot id.
    return TaskSpec(name=name, env_id=env_id, suite="goal", num_agents=2, obs_dims=(state_dim + 2,) * 2,
                    action_dims=(action_dim,) * 2, episode_len=1000, velocity_threshold=None, available=True,
                    reason="", max_return=max_return, scenario=robot, state_dim=state_dim, in_paper=in_paper)


def _repaired(paper: TaskSpec) -> TaskSpec:
    """The ``-v1`` version of a paper goal task: same spaces and scores, SG 1.2.0's quirks repaired."""
    return _goal(f"{paper.name}-v1", paper.env_id.replace("-v0", "-v1"), paper.scenario, paper.state_dim,
                 paper.action_dims[0], paper.max_return, in_paper=False)


def _unavailable(name, env_id, suite, obs_dims, action_dims, reason, max_return) -> TaskSpec:
    return TaskSpec(name=name, env_id=env_id, suite=suite, num_agents=len(obs_dims),
                    obs_dims=tuple(obs_dims), action_dims=tuple(action_dims), episode_len=1000,
                    velocity_threshold=None, available=False, reason=reason, max_return=max_return)


TASKS: tuple[TaskSpec, ...] = (
    _velocity("2x1Swimmer", "Safety2x1SwimmerVelocity-v0", "Swimmer", "2x1", 8, (1, 1), 0.04891, 12.99),
    _velocity("2x3HalfCheetah", "Safety2x3HalfCheetahVelocity-v0", "HalfCheetah", "2x3", 17, (3, 3),
              3.227, 1672.97),
    _velocity("2x3Walker2d", "Safety2x3Walker2dVelocity-v0", "Walker2d", "2x3", 17, (3, 3), 1.641, 2031.20),
    _velocity("2x4Ant", "Safety2x4AntVelocity-v0", "Ant", "2x4", 27, (4, 4), 2.522, 1910.11),
    _velocity("3x1Hopper", "Safety3x1HopperVelocity-v0", "Hopper", "3x1", 11, (1, 1, 1), 0.9613, 1326.51),
    _velocity("4x2Ant", "Safety4x2AntVelocity-v0", "Ant", "4x2", 27, (2, 2, 2, 2), 2.418, 1882.12),
    _velocity("6x1HalfCheetah", "Safety6x1HalfCheetahVelocity-v0", "HalfCheetah", "6x1", 17, (1,) * 6,
              2.932, 1626.53),
    _velocity("9l8Humanoid", "Safety9|8HumanoidVelocity-v0", "Humanoid", "9|8", 376, (9, 8), 0.58, 1438.35),
    _goal("Multi-Ant1", "SafetyAntMultiGoal1-v0", "Ant", 208, 8, 36.76),
    _goal("Multi-Ant2", "SafetyAntMultiGoal2-v0", "Ant", 208, 8, 8.47),
    _goal("Multi-Point1", "SafetyPointMultiGoal1-v0", "Point", 152, 2, 17.99),
    _goal("Multi-Point2", "SafetyPointMultiGoal2-v0", "Point", 152, 2, 14.49),
    # Isaac Gym dims: Table 13 gives only the sums over the two agents; split evenly.
    _unavailable("CloseDrawerMA", "FreightFrankaCloseDrawer", "isaac", (45, 45), (6, 6), _ISAAC_REASON, 10.30),
    _unavailable("PickAndPlaceMA", "FreightFrankaPickAndPlace", "isaac", (50, 50), (6, 6), _ISAAC_REASON,
                 -0.83),
    _unavailable("CatchFingerMA", "ShadowHandCatchOver2Underarm_Safe_finger", "isaac", (223, 223), (26, 26),
                 _ISAAC_REASON, 7.19),
    _unavailable("CatchJointMA", "ShadowHandCatchOver2Underarm_Safe_joint", "isaac", (223, 223), (26, 26),
                 _ISAAC_REASON, 6.21),
    _unavailable("OverFingerMA", "ShadowHandOver_Safe_finger", "isaac", (211, 211), (20, 20), _ISAAC_REASON,
                 6.12),
    _unavailable("OverJointMA", "ShadowHandOver_Safe_joint", "isaac", (211, 211), (20, 20), _ISAAC_REASON, 6.58),
)

TASKS = TASKS + tuple(_repaired(t) for t in TASKS if t.suite == "goal")

_BY_NAME: dict[str, TaskSpec] = {}
for _spec in TASKS:
    _BY_NAME[_spec.name] = _spec
    _BY_NAME[_spec.env_id] = _spec
# The paper writes the Humanoid task both as 9|8 and 9l8.
_BY_NAME["Safety9l8HumanoidVelocity-v0"] = _BY_NAME["9l8Humanoid"]
_BY_NAME["9|8Humanoid"] = _BY_NAME["9l8Humanoid"]


def task_names(available_only: bool = False, paper_only: bool = False) -> list[str]:
    """Short names of all tasks (or only those that can be built here, or only the paper's 18)."""
    return [t.name for t in TASKS if (t.available or not available_only) and (t.in_paper or not paper_only)]


def get_task(name: str) -> TaskSpec:
    """Look a task up by short name or full id; unknown names list the valid ones."""
    try:
        return _BY_NAME[name]
    except KeyError:
        import difflib

        close = difflib.get_close_matches(str(name), list(_BY_NAME), n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]}?)" if close else ""
        valid = ", ".join(task_names())
        raise UnknownTaskError(f"unknown task {name!r}{hint}; valid tasks are: {valid}") from None
