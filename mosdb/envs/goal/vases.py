"""Resting vases are frozen out of the physics until something can reach them: the speed-up that
makes level 2 fast, with the same dynamics.

A vase at rest on the floor costs MuJoCo four condim-6 contacts (40 constraint rows) per physics
step for nothing: it does not move (its speed sits around 1e-11 m/s). A vase that rests (linear and
angular speed below ``FREEZE_SPEED``, four orders under the 1e-4 m/s of the vase-velocity cost),
touches nothing but the floor and has no robot or moving vase close is frozen: its velocity is set
to 0, its collisions are switched off and gravity compensation holds it in place, where it would
have stayed to within 1e-10 m. A frozen vase that a robot or a moving vase could reach before the
next check (radii from the robots' measured reach and travel, with a factor 2 to spare) is woken:
collisions and gravity come back and it simulates as before. Checks run after every env step and,
for the Ant, also every 2 of its 10 physics steps. This is MuJoCo's own sleeping (``mjENBL_SLEEP``, which does
not support the Ant's RK4 integrator) done per vase; ``GoalEnv(..., freeze_resting_vases=False)``
turns it off.
"""

from __future__ import annotations

import mujoco
import numpy as np

FREEZE_SPEED = 1e-8
"""A vase slower than this (m/s and rad/s) counts as resting: a placed vase settles below it within
about 15 Point steps (2 Ant steps) and a resting vase in the full simulation jitters at 1e-11..1e-9."""
VASE_REACH = 0.175
"""Largest horizontal distance from a vase's centre to its surface (half-diagonal of a tilted box)."""
CHECKS_PER_STEP = {"Point": 1, "Ant": 5}
"""Wake checks per env step: the Ant's 10 physics steps run as 5 x 2 with checks in between (the
same physics), so that a wake radius covers 2 physics steps of travel instead of 10. An awake
resting vase costs the Ant about a quarter of its physics time, so the smaller radius pays."""
WAKE_RADIUS = {"Point": 0.5, "Ant": 0.65}
"""Robot-to-vase distance under which a vase is kept awake: the robot's reach (Point 0.16, Ant 0.30)
plus the vase's, plus twice the largest travel of a robot geom between two checks seen under
random, bang-bang and constant actions (Point 0.02 per env step, Ant 0.064 per 2 physics steps),
rounded up."""


class VaseFreezer:
    """Freezes resting vases and wakes them before anything can touch them."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, vase_bodies: np.ndarray, robot: str,
                 step_dt: float, enabled: bool = True):
        self.model, self.data = model, data
        self.enabled = enabled and len(vase_bodies) > 0
        self.bodies = vase_bodies
        self.checks = CHECKS_PER_STEP[robot]
        self.wake_radius, self.check_dt = WAKE_RADIUS[robot], step_dt / self.checks
        self.geoms = np.array([np.flatnonzero(model.geom_bodyid == b)[0] for b in vase_bodies], dtype=int)
        self.contype = model.geom_contype[self.geoms].copy()
        self.conaffinity = model.geom_conaffinity[self.geoms].copy()
        dofs = np.array([model.body_dofadr[b] for b in vase_bodies], dtype=int)
        self.dofs = dofs[:, None] + np.arange(6)  # free joint: linear, then angular velocity
        self.floor = model.geom("floor").id
        self.geom_vase = np.full(model.ngeom, -1, dtype=int)
        self.geom_vase[self.geoms] = np.arange(len(vase_bodies))
        model.body_gravcomp[vase_bodies] = 0.0
        self.frozen = np.zeros(len(vase_bodies), dtype=bool)

    @property
    def any_frozen(self) -> bool:
        return bool(self.frozen.any())

    def wake_near(self, robots_xy: np.ndarray, vases_xy: np.ndarray, vase_qvel: np.ndarray) -> None:
        """Mid-step check: wake the frozen vases that a robot or a moving vase could now reach."""
        self.update(robots_xy, vases_xy, vase_qvel, None)

    def reset(self) -> None:
        """Wake every vase (call before ``mj_forward`` of a new episode)."""
        self._set(np.ones(len(self.frozen), dtype=bool), frozen=False)

    def update(self, robots_xy: np.ndarray, vases_xy: np.ndarray, vase_qvel: np.ndarray,
               pairs: np.ndarray | None) -> None:
        """After a step (the state the next step starts from): wake the frozen vases that a robot or a
        moving vase could reach during the next step, freeze the awake ones that rest, touch only the
        floor and have nothing close.

        Args:
            robots_xy: (2, 2); vases_xy: (V, 2); vase_qvel: (V, 6) free-joint velocities;
            pairs: (ncon, 2) geom ids of the current contacts; None: only wake (a mid-step check).
        """
        if not self.enabled:
            return
        lin = np.sqrt((vase_qvel[:, :3] ** 2).sum(-1))
        resting = (lin < FREEZE_SPEED) & (np.sqrt((vase_qvel[:, 3:] ** 2).sum(-1)) < FREEZE_SPEED)
        candidates = resting & ~self.frozen if pairs is not None else np.zeros_like(resting)
        if not (candidates.any() or self.frozen.any()):
            return
        gaps = np.sqrt(((vases_xy[:, None, :] - robots_xy[None, :, :]) ** 2).sum(-1))
        near = (gaps < self.wake_radius).any(axis=1)
        moving = ~self.frozen & ~resting
        if moving.any():
            gaps = np.sqrt(((vases_xy[:, None, :] - vases_xy[None, moving, :]) ** 2).sum(-1))
            near |= (gaps < 2 * VASE_REACH + 2 * lin[moving] * self.check_dt + 0.1).any(axis=1)
        self._set(self.frozen & near, frozen=False)
        candidates &= ~near
        if candidates.any() and pairs is not None and len(pairs):
            vase = self.geom_vase[pairs]
            # A contact between a vase and anything but the floor keeps the vase awake.
            for a, b in ((0, 1), (1, 0)):
                candidates[vase[(vase[:, a] >= 0) & (pairs[:, b] != self.floor), a]] = False
        self._set(candidates, frozen=True)

    def _set(self, mask: np.ndarray, frozen: bool) -> None:
        idx = np.flatnonzero(mask)
        if idx.size == 0:
            return
        m, d = self.model, self.data
        m.body_gravcomp[self.bodies[idx]] = 1.0 if frozen else 0.0
        m.geom_contype[self.geoms[idx]] = 0 if frozen else self.contype[idx]
        m.geom_conaffinity[self.geoms[idx]] = 0 if frozen else self.conaffinity[idx]
        if frozen:
            d.qvel[self.dofs[idx]] = 0.0
            d.qacc_warmstart[self.dofs[idx]] = 0.0
        self.frozen[idx] = frozen
