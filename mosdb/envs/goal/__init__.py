"""MOS Goal: Safety-Gymnasium 1.2.0's multi-agent MultiGoal tasks (Point and Ant, levels 1 and 2)
rebuilt natively on MuJoCo, because Safety-Gymnasium does not import on Python 3.11.

Modules: ``models`` (the MJCF, written in code), ``layout`` (seeded placement with keep-outs),
``lidar`` (vectorized pseudo-lidar), ``vases`` (freezing resting vases), ``env`` (:class:`GoalEnv`).

Two versions of each task. The paper's names (``Multi-Point1`` ..., ids ``Safety...MultiGoal<l>-v0``)
keep Safety-Gymnasium 1.2.0's behaviour, quirks included, so that data and scores compare with the
paper's, whose MOS Goal data came from it. ``<name>-v1`` (``Safety...MultiGoal<l>-v1``) repairs the
quirks. :class:`~mosdb.envs.goal.layout.GoalRules` lists them, one field each, with what SG does:

1. Point control (``point_motors_by_tag``): agent_0's action drives both robots' forward motors and
   agent_1's both turn motors (v1: each agent its own robot). With SG's mapping MOSDB's Point
   physics equals SG's (1e-16 at step 1, issue 17).
2. Robot 1's spawn (``robot1_keepout_of_last_object``): checked with a vase's keep-out 0.15. Measured
   (``benchmarks/fidelity/goal_rules.py``, ``benchmarks/results/fidelity/goal_rules.txt``): robot 1
   starts within 0.45 m of a hazard centre in about 40% (level 1) / 27% (level 2) of resets,
   against the 39% / 25% measured on SG itself (issue 17); v1: 0%.
3. Vase memory (``vase_memory_persists``, level 2): starts at agent_0, never cleared (v1: per episode).
4. Ant contact geoms (``ant_contact_geom_slices``): agent i owns geoms [2i, 2i+2) of the robots' geom
   list, so robot-robot contact is never charged on the Ant (v1: full geom sets).
5. Goal resampling (``goal_draw_sg``): both goals drawn per try, blue checked against the new red,
   both retried when either fails, only the reached one moved; robot 1 is left out of the check
   (SG's layout holds robot 0 alone once a goal is met). SG also draws both goals once at reset and
   discards them; that draw only consumes random numbers and is skipped. v1: only the reached goal
   is drawn, clear of both robots and every object where it stands now, its old spot included.
6. Ant reset noise (``shared_ant_joint_noise``): one draw for both robots (v1: one per robot).
7. Instability (``truncate_on_instability``): SG continues after MuJoCo resets the physics (the
   bindings raise nothing, so its exception branch never runs); v1 truncates the episode.

What differs from Safety-Gymnasium in both versions, and why:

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
- The state lists robot 0's sensors and lidars, then robot 1's (the layout of the commits with
  ``multi_point.xml``); each agent's local observation is its robot's half.
- Resting vases are frozen out of the physics until something can reach them (``vases.py``): the
  same states while untouched; a push diverges from the unfrozen run only as any 1e-10 perturbation
  of a chaotic push does.
- Hazard cost is charged strictly inside (distance < 0.2), as Safety-Gymnasium's indicator of a sum
  of (size - distance) terms is. Safety-Gymnasium's reward clip is a no-op (it assigns to a loop
  variable), so rewards are not clipped here either.
"""

from mosdb.envs.goal.env import GoalEnv
from mosdb.envs.goal.layout import GOAL_TASKS, GoalRules, GoalTaskConfig, Layout, sample_layout
from mosdb.envs.goal.lidar import pseudo_lidar

__all__ = ["GOAL_TASKS", "GoalEnv", "GoalRules", "GoalTaskConfig", "Layout", "pseudo_lidar", "sample_layout"]
