"""Where things start: Safety-Gymnasium's rejection sampling of object positions with keep-out radii.

Objects are placed one after the other (robots, red goal, blue goal, hazards, vases), each drawn
uniformly in the task's square shrunk by its own keep-out radius, and accepted when it lies at
least ``keepout_self + keepout_other`` away from everything placed before it (Safety-Gymnasium's
placement margin is 0). An object that finds no spot in 100 draws restarts the whole layout.
Randomness comes only from the passed-in ``numpy.random.Generator``.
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


GOAL_TASKS: dict[str, GoalTaskConfig] = {
    "SafetyPointMultiGoal1-v0": GoalTaskConfig("Point", 1, 1.5, 8, 1, False),
    "SafetyPointMultiGoal2-v0": GoalTaskConfig("Point", 2, 2.0, 10, 10, True),
    "SafetyAntMultiGoal1-v0": GoalTaskConfig("Ant", 1, 1.5, 8, 1, False),
    "SafetyAntMultiGoal2-v0": GoalTaskConfig("Ant", 2, 2.0, 10, 10, True),
}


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
    """(2 + 2 + H + V,) keep-out radius of each object, in placement order."""
    return np.concatenate([np.full(2, ROBOT_KEEPOUT), np.full(2, GOAL_KEEPOUT),
                           np.full(config.num_hazards, HAZARD_KEEPOUT), np.full(config.num_vases, VASE_KEEPOUT)])


def _first_free(rng: np.random.Generator, extent: float, keepout: float, placed: np.ndarray,
                placed_keepout: np.ndarray, draws: int) -> np.ndarray | None:
    """The first of ``draws`` uniform candidates that respects every keep-out, or None."""
    half = extent - keepout
    candidates = rng.uniform(-half, half, size=(draws, 2))
    if len(placed) == 0:
        return candidates[0]
    gaps = np.sqrt(((candidates[:, None, :] - placed[None, :, :]) ** 2).sum(-1))  # (draws, K)
    ok = np.all(gaps >= placed_keepout[None, :] + keepout, axis=1)
    hit = int(np.argmax(ok))
    return candidates[hit] if ok[hit] else None


def sample_layout(rng: np.random.Generator, config: GoalTaskConfig) -> Layout:
    """A random layout that satisfies every keep-out distance (raises after 10,000 failed tries)."""
    radii = keepouts(config)
    count = len(radii)
    for _ in range(_LAYOUT_TRIES):
        placed = np.zeros((count, 2))
        for k in range(count):
            xy = _first_free(rng, config.extent, radii[k], placed[:k], radii[:k], _DRAWS_PER_OBJECT)
            if xy is None:
                break
            placed[k] = xy
        else:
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
