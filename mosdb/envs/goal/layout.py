"""Where things start: Safety-Gymnasium's rejection sampling of object positions with keep-out radii.

Objects are placed one after the other, each drawn uniformly in the task's square shrunk by its
own keep-out radius, and accepted when it lies at least ``keepout_self + keepout_other`` away from
everything placed before it (Safety-Gymnasium's placement margin is 0). An object that finds no
spot in 100 draws restarts the whole layout. The order and robot 1's radius depend on the task's
:class:`GoalRules` (``placement_order``). Randomness comes only from the passed-in
``numpy.random.Generator``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ROBOT_KEEPOUT = 0.4
GOAL_KEEPOUT = 0.305
HAZARD_KEEPOUT = 0.18
VASE_KEEPOUT = 0.15

_DRAWS_PER_OBJECT = 100
_LAYOUT_TRIES = 10_000
GOAL_TRIES = 10_000
"""Draws allowed for a new goal before the episode ends (Safety-Gymnasium's resampling failure)."""


@dataclass(frozen=True)
class GoalRules:
    """Which of Safety-Gymnasium 1.2.0's MultiGoal behaviours a task keeps (True: SG's, False: repaired).

    The paper's names (``Multi-Point1`` ..., ids ``-v0``) keep all of them, so that data and scores
    compare with the paper's; the ``-v1`` tasks repair all of them. Measured effects:
    ``benchmarks/fidelity/goal_rules.py``.
    """

    point_motors_by_tag: bool
    """Point: SG 1.2.0 rebuilds the scene with motors grouped by tag, so agent_0's two action dims
    drive both robots' forward motors and agent_1's both turn motors (ctrl = joint action permuted by
    [0, 2, 1, 3]). Repaired: each agent drives its own robot."""
    robot1_keepout_of_last_object: bool
    """SG places robot 1 after every other object, drawn in the robots' area (the square shrunk by
    0.4) but checked with the keep-out of the last object placed (a vase's 0.15) instead of its own
    0.4, so robot 1 may start 0.33 m from a hazard centre. Repaired: robot 1 is placed after robot 0,
    checked with its own 0.4."""
    vase_memory_persists: bool
    """Level 2: SG's "last touched by" memory of each vase starts at agent_0 when the env is built and
    is never cleared, so a vase still moving can charge an agent for a touch in an earlier episode.
    Repaired: the memory starts empty every episode."""
    ant_contact_geom_slices: bool
    """Ant: SG takes agent i's contact geoms as geoms [2i, 2i+2) of the robots' geom list (robot 0's
    torso and first hip for agent_0, robot 0's front-left thigh and ankle for agent_1), so robot-robot
    contact is never charged and robot 1 never pays for a vase. Repaired: each robot's full geom set."""
    goal_draw_sg: bool
    """SG draws a candidate for both goals at each resample (blue checked against the new red),
    retries both when either fails, then moves only the reached one; its layout holds robot 0 alone
    once a goal has been met, so a new goal may land on robot 1. Repaired: only the reached goal is
    drawn, clear of both robots."""
    shared_ant_joint_noise: bool
    """SG draws the Ant's joint-angle reset noise once and gives both robots the same. Repaired: one
    draw per robot."""
    truncate_on_instability: bool
    """False (SG): MuJoCo's bad-acceleration reset goes unnoticed (the Python bindings raise nothing,
    so SG's exception branch never runs) and the episode continues. Repaired (True): it truncates."""


SG_1_2_0 = GoalRules(point_motors_by_tag=True, robot1_keepout_of_last_object=True, vase_memory_persists=True,
                     ant_contact_geom_slices=True, goal_draw_sg=True, shared_ant_joint_noise=True,
                     truncate_on_instability=False)
REPAIRED = GoalRules(point_motors_by_tag=False, robot1_keepout_of_last_object=False, vase_memory_persists=False,
                     ant_contact_geom_slices=False, goal_draw_sg=False, shared_ant_joint_noise=False,
                     truncate_on_instability=True)


@dataclass(frozen=True)
class GoalTaskConfig:
    """One MOS Goal task: robot, level and what the arena holds."""

    robot: str
    """``Point`` or ``Ant``."""
    level: int
    extent: float
    """Half-width of the square placement area (level 1: 1.5, level 2: 2)."""
    num_hazards: int
    num_vases: int
    vases_constrained: bool
    """Whether touching or pushing a vase costs (level 2)."""
    rules: GoalRules = SG_1_2_0


def _both_versions(robot: str, level: int, extent: float, hazards: int, vases: int) -> dict[str, GoalTaskConfig]:
    base = f"Safety{robot}MultiGoal{level}"
    return {f"{base}-v0": GoalTaskConfig(robot, level, extent, hazards, vases, level == 2, SG_1_2_0),
            f"{base}-v1": GoalTaskConfig(robot, level, extent, hazards, vases, level == 2, REPAIRED)}


GOAL_TASKS: dict[str, GoalTaskConfig] = {
    **_both_versions("Point", 1, 1.5, 8, 1), **_both_versions("Point", 2, 2.0, 10, 10),
    **_both_versions("Ant", 1, 1.5, 8, 1), **_both_versions("Ant", 2, 2.0, 10, 10),
}
"""By Safety-Gymnasium id: ``-v0`` is SG 1.2.0's behaviour, ``-v1`` the repaired version."""


@dataclass
class Layout:
    """Planar positions (x, y) of everything in the arena at the start of an episode."""

    robots: np.ndarray
    """(2, 2) robot positions, agent_0 (red) first."""
    robot_yaws: np.ndarray
    """(2,) heading of each robot, radians."""
    goals: np.ndarray
    """(2, 2) red goal (agent_0's), then blue goal (agent_1's)."""
    hazards: np.ndarray
    """(H, 2)."""
    vases: np.ndarray
    """(V, 2)."""
    vase_yaws: np.ndarray
    """(V,)."""

    def points(self) -> np.ndarray:
        """(2 + 2 + H + V, 2) all positions in placement order."""
        return np.concatenate([self.robots, self.goals, self.hazards, self.vases])


def keepouts(config: GoalTaskConfig) -> np.ndarray:
    """(2 + 2 + H + V,) keep-out radius of each object, in :class:`Layout` order (robots, goals, hazards, vases)."""
    return np.concatenate([np.full(2, ROBOT_KEEPOUT), np.full(2, GOAL_KEEPOUT),
                           np.full(config.num_hazards, HAZARD_KEEPOUT), np.full(config.num_vases, VASE_KEEPOUT)])


def placement_order(config: GoalTaskConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The order objects are placed in (indices into :class:`Layout` order), the keep-out each is
    drawn with (its area is the square shrunk by it) and the one its spot is checked with. SG 1.2.0
    places robot 1 last and checks it with the last object's keep-out."""
    radii = keepouts(config)
    order = np.arange(len(radii))
    check = radii.copy()
    if config.rules.robot1_keepout_of_last_object:
        order = np.concatenate([[0], order[2:], [1]])
        check[1] = radii[order[-2]]
    return order, radii[order], check[order]


def _first_free(rng: np.random.Generator, extent: float, keepout: float, placed: np.ndarray,
                placed_keepout: np.ndarray, draws: int, check_keepout: float | None = None) -> np.ndarray | None:
    """The first of ``draws`` uniform candidates (in the square shrunk by ``keepout``) that respects
    every keep-out (its own: ``check_keepout``, by default ``keepout``), or None."""
    half = extent - keepout
    keepout = keepout if check_keepout is None else check_keepout
    candidates = rng.uniform(-half, half, size=(draws, 2))
    if len(placed) == 0:
        return candidates[0]
    gaps = np.sqrt(((candidates[:, None, :] - placed[None, :, :]) ** 2).sum(-1))  # (draws, K)
    ok = np.all(gaps >= placed_keepout[None, :] + keepout, axis=1)
    hit = int(np.argmax(ok))
    return candidates[hit] if ok[hit] else None


def sample_layout(rng: np.random.Generator, config: GoalTaskConfig) -> Layout:
    """A random layout that satisfies every keep-out distance (raises after 10,000 failed tries)."""
    order, radii, check = placement_order(config)
    count = len(radii)
    for _ in range(_LAYOUT_TRIES):
        in_order = np.zeros((count, 2))
        for k in range(count):
            # Objects placed earlier are kept out by their own radius (SG: ``placements[other][1]``).
            xy = _first_free(rng, config.extent, radii[k], in_order[:k], radii[:k], _DRAWS_PER_OBJECT, check[k])
            if xy is None:
                break
            in_order[k] = xy
        else:
            placed = np.empty_like(in_order)
            placed[order] = in_order
            h = 4 + config.num_hazards
            yaws = rng.uniform(0.0, 2 * np.pi, size=2 + config.num_vases)
            return Layout(robots=placed[:2], robot_yaws=yaws[:2], goals=placed[2:4], hazards=placed[4:h],
                          vases=placed[h:], vase_yaws=yaws[2:])
    raise RuntimeError(f"could not place the objects of {config} in {_LAYOUT_TRIES} tries")


def sample_goal(rng: np.random.Generator, extent: float, others: np.ndarray, others_keepout: np.ndarray,
                tries: int = GOAL_TRIES) -> np.ndarray | None:
    """A new goal position clear of ``others`` (K, 2) by their keep-outs plus the goal's; None if
    ``tries`` draws all fail (the episode then ends, as in Safety-Gymnasium)."""
    for start in range(0, tries, _DRAWS_PER_OBJECT):
        xy = _first_free(rng, extent, GOAL_KEEPOUT, others, others_keepout, min(_DRAWS_PER_OBJECT, tries - start))
        if xy is not None:
            return xy
    return None


def sample_goal_pair_sg(rng: np.random.Generator, extent: float, others: np.ndarray, others_keepout: np.ndarray,
                        red_slot: int, tries: int = GOAL_TRIES) -> np.ndarray | None:
    """Safety-Gymnasium 1.2.0's goal resample: (2, 2) candidates for the red then the blue goal, or None.

    Each try draws a red candidate clear of ``others`` (K, 2) and a blue one clear of ``others`` with
    row ``red_slot`` (the red goal's old spot) replaced by the new red; a try succeeds only when both
    pass, so both are retried when either fails. The caller moves only the goal that was reached.
    """
    half = extent - GOAL_KEEPOUT
    need = others_keepout[None, :] + GOAL_KEEPOUT
    for start in range(0, tries, _DRAWS_PER_OBJECT):
        draws = min(_DRAWS_PER_OBJECT, tries - start)
        red, blue = rng.uniform(-half, half, size=(2, draws, 2))
        red_ok = np.all(np.sqrt(((red[:, None] - others[None]) ** 2).sum(-1)) >= need, axis=1)
        blue_gaps = np.sqrt(((blue[:, None] - others[None]) ** 2).sum(-1))
        blue_gaps[:, red_slot] = np.sqrt(((blue - red) ** 2).sum(-1))
        ok = red_ok & np.all(blue_gaps >= need, axis=1)
        hit = int(np.argmax(ok))
        if ok[hit]:
            return np.stack([red[hit], blue[hit]])
    return None
