"""MOS Goal: Safety-Gymnasium 1.2.0's multi-agent MultiGoal tasks (Point and Ant, levels 1 and 2)
rebuilt natively on MuJoCo, because Safety-Gymnasium does not import on Python 3.11.

Modules: ``models`` (the MJCF, written in code), ``layout`` (seeded placement with keep-outs),
``lidar`` (vectorized pseudo-lidar), ``vases`` (freezing resting vases), ``env`` (:class:`GoalEnv`).

What differs from Safety-Gymnasium, and why:

- Engine: MuJoCo 4.0.1 instead of the pinned 2.3.3, same MJCF parameters (bodies, joints, defaults,
  actuators, timestep 0.002 Euler for Point, 0.01 RK4 for Ant, 10 physics steps per env step).
  Rendering-only parts (lights, cameras, textures) and the unobserved subtree sensors are left out,
  and so are the goal and hazard cylinders: they collide with nothing (contype 0), only the
  renderer sees them, and as bodies they cost about 9% of the Ant's physics; they live in numpy.
- One model per env, compiled once; a reset moves the objects (qpos, body positions) instead of
  rebuilding and recompiling the XML. Point robots are placed through their slide joints instead of
  a rotated body frame: the same dynamics (both slides have the same damping).
- Randomness: a ``numpy.random.Generator`` seeded by the reset seed (Safety-Gymnasium: a
  ``RandomState``), with the same rejection sampling (100 draws per object, restart on failure)
  drawn in batches, so the same seed gives other layouts than Safety-Gymnasium, from the same
  distribution. Yaws are drawn for robots and vases only (hazards and goals are round).
- A reached goal is resampled on its own, red before blue, clear of every object where it stands
  now (its old spot included). Safety-Gymnasium draws candidates for both goals and retries both
  when either fails, then moves only the reached one; some 1.2.0-era commits even run this every
  step, because ``goal_achieved`` is a tuple and always true. Same rule, slightly different draws.
- Each agent drives its own robot (agent_0's action to robot 0). Some 1.2.0-era commits map the
  Point's actions with ``actuator_index=[0, 2], delta=1``, which hands agent_0 both robots' forward
  motors and agent_1 both turn motors; we follow the contiguous per-robot mapping of the others.
- The state lists robot 0's sensors and lidars, then robot 1's (the layout of the commits with
  ``multi_point.xml``); each agent's local observation is its robot's half.
- The vase "last touched by" memory is reset each episode (Safety-Gymnasium keeps it across
  episodes, so a vase could charge an agent for a touch in an earlier episode).
- Resting vases are frozen out of the physics until something can reach them (``vases.py``): the
  same states while untouched; a push diverges from the unfrozen run only as any 1e-10 perturbation
  of a chaotic push does.
- A MuJoCo instability (bad-acceleration reset) truncates the episode; Safety-Gymnasium also
  truncates but returns a scalar -10 in place of the per-agent rewards.
- Hazard cost is charged strictly inside (distance < 0.2), as Safety-Gymnasium's indicator of a sum
  of (size - distance) terms is. Safety-Gymnasium's reward clip is a no-op (it assigns to a loop
  variable), so rewards are not clipped here either.
"""

from mosdb.envs.goal.env import GoalEnv
from mosdb.envs.goal.layout import GOAL_TASKS, GoalTaskConfig, Layout, sample_layout
from mosdb.envs.goal.lidar import pseudo_lidar

__all__ = ["GOAL_TASKS", "GoalEnv", "GoalTaskConfig", "Layout", "pseudo_lidar", "sample_layout"]
