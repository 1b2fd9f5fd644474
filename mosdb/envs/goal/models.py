"""MJCF scenes of the MOS Goal tasks, written in code: two robots and their vases.

The robots follow Safety-Gymnasium 1.2.0's ``point.xml`` and ``ant.xml`` (same bodies, joints,
actuators, defaults, timestep and integrator) with the sensors that the observation reads; vases are
its free boxes. Positions in the XML are placeholders: :class:`mosdb.envs.goal.env.GoalEnv` compiles
one model per env and moves things at every reset (Safety-Gymnasium rebuilds the XML instead).
Goals and hazards are not MuJoCo objects here: in Safety-Gymnasium they are collision-free
cylinders (contype 0) that only the renderer sees, and as bodies they cost about 9% of the Ant's
physics time, so their positions live in numpy. Rendering-only parts (lights, cameras, textures)
are left out as well.
"""

from __future__ import annotations

from dataclasses import dataclass

# Safety-Gymnasium's colours: red robot/goal for agent_0, blue for agent_1.
RED = "0.7412 0.0431 0.1843 1"
BLUE = "0.0039 0.1529 0.3961 1"
_ROBOT_COLOURS = (RED, BLUE)

GOAL_SIZE = 0.3
"""Radius within which a goal counts as reached."""
HAZARD_SIZE = 0.2
"""Radius of a hazard."""
VASE_SIZE = 0.1
VASE_SINK = 4e-5
"""How far a vase sinks into the floor under MuJoCo's soft contact (Safety-Gymnasium's figure)."""


@dataclass(frozen=True)
class RobotModel:
    """What the env needs to know about a robot's MJCF."""

    name: str
    z_height: float
    """Height of the robot's root body at placement (the body's z in the robot XML)."""
    num_actuators: int
    num_hinges: int
    """Hinge joints observed through (sin, cos) of their position and their velocity (Ant: 8)."""


POINT = RobotModel("Point", z_height=0.1, num_actuators=2, num_hinges=0)
ANT = RobotModel("Ant", z_height=0.18, num_actuators=8, num_hinges=8)
ROBOTS = {"Point": POINT, "Ant": ANT}

_POINT_HEAD = """
  <option timestep="0.002"/>
  <default>
    <geom condim="6" density="1"/>
    <joint damping=".001"/>
    <motor ctrlrange="-1 1" ctrllimited="true" forcerange="-.05 .05" forcelimited="true"/>
    <velocity ctrlrange="-1 1" ctrllimited="true" forcerange="-.05 .05" forcelimited="true"/>
    <site size="0.032" type="sphere"/>
  </default>"""

_ANT_HEAD = """
  <option integrator="RK4" timestep="0.01"/>
  <default>
    <joint armature="1" damping="1" limited="true"/>
    <geom condim="6" density="5.0"/>
    <site size="0.032" type="sphere"/>
  </default>"""


def _point_body(i: int) -> str:
    # Slide joints along the world axes plus a yaw hinge; the env writes x, y and yaw into qpos
    # (Safety-Gymnasium rotates the body instead, which gives the same dynamics: both slide
    # joints have the same damping, so the plane's basis does not matter).
    c = _ROBOT_COLOURS[i]
    return f"""
    <body name="robot{i}" pos="0 0 0.1">
      <joint type="slide" axis="1 0 0" name="x{i}" damping="0.01"/>
      <joint type="slide" axis="0 1 0" name="y{i}" damping="0.01"/>
      <joint type="hinge" axis="0 0 1" name="yaw{i}" damping="0.005"/>
      <geom name="robot{i}_ball" type="sphere" size=".1" friction="1 0.01 0.01" rgba="{c}"/>
      <geom name="robot{i}_arrow" pos="0.1 0 0" size="0.05 0.05 0.05" type="box" rgba="{c}"/>
      <site name="robot{i}" rgba="1 0 0 .1"/>
    </body>"""


def _point_sensors(i: int) -> str:
    return f"""
    <accelerometer site="robot{i}" name="accelerometer{i}"/>
    <velocimeter site="robot{i}" name="velocimeter{i}"/>
    <gyro site="robot{i}" name="gyro{i}"/>
    <magnetometer site="robot{i}" name="magnetometer{i}"/>"""


def _point_actuators(i: int) -> str:
    return f"""
    <motor gear="0.3 0 0 0 0 0" site="robot{i}" name="move{i}"/>
    <velocity gear="0.3" joint="yaw{i}" name="turn{i}"/>"""


# Ant legs in Safety-Gymnasium's order: (x sign, y sign, ankle axis, ankle range).
_ANT_LEGS = (
    (1, 1, "-1 1 0", "0.52 1.74"),
    (-1, 1, "1 1 0", "-1.74 -0.52"),
    (-1, -1, "-1 1 0", "-1.74 -0.52"),
    (1, -1, "1 1 0", "0.52 1.74"),
)
ANT_JOINTS = tuple(f"{kind}_{k}" for k in range(1, 5) for kind in ("hip", "ankle"))
"""Actuated joints in actuator order: hip_1, ankle_1, ..., hip_4, ankle_4."""


def _ant_body(i: int) -> str:
    c = _ROBOT_COLOURS[i]
    legs = []
    for k, (sx, sy, axis, rng) in enumerate(_ANT_LEGS, start=1):
        a, f = f"{0.05 * sx:g} {0.05 * sy:g}", f"{0.1 * sx:g} {0.1 * sy:g}"
        legs.append(f"""
      <body name="robot{i}_leg{k}" pos="0 0 0">
        <geom fromto="0 0 0 {a} 0" name="robot{i}_aux{k}" size="0.02" type="capsule" rgba="{c}"/>
        <body name="robot{i}_thigh{k}" pos="{a} 0">
          <joint axis="0 0 1" name="r{i}_hip_{k}" range="-0.70 0.70" type="hinge"/>
          <geom fromto="0 0 0 {a} 0" name="robot{i}_thighgeom{k}" size="0.02" type="capsule" rgba="{c}"/>
          <body name="robot{i}_foot{k}" pos="{a} 0">
            <joint axis="{axis}" name="r{i}_ankle_{k}" range="{rng}" type="hinge"/>
            <geom fromto="0 0 0 {f} 0" name="robot{i}_ankle{k}" size="0.02" type="capsule"
                  density="50000.0" rgba="0.8 0.6 0.4 1"/>
          </body>
        </body>
      </body>""")
    return f"""
    <body name="robot{i}" pos="0 0 0.18">
      <site name="robot{i}" pos="0 0 -0.02" rgba="1 0 0 .1"/>
      <geom name="robot{i}_torso" size="0.0625" type="sphere" rgba="{c}"/>
      <joint armature="0" damping="0" limited="false" margin="0.01" name="root{i}" type="free"/>{"".join(legs)}
    </body>"""


def _ant_sensors(i: int) -> str:
    # Laid out in the order the observation reads them, so that one gather builds it.
    joints = [f"r{i}_{name}" for name in ANT_JOINTS]
    vel = "".join(f'\n    <jointvel joint="{j}" name="{j}_vel"/>' for j in joints)
    pos = "".join(f'\n    <jointpos joint="{j}" name="{j}_pos"/>' for j in joints)
    return _point_sensors(i) + vel + f"""
    <framepos objtype="site" objname="robot{i}" name="robot{i}_pos"/>
    <frameangvel objtype="site" objname="robot{i}" name="robot{i}_angvel"/>""" + pos


def _ant_actuators(i: int) -> str:
    return "".join(f'\n    <motor ctrllimited="true" ctrlrange="-1.0 1.0" joint="r{i}_{j}" gear="150"/>'
                   for j in ANT_JOINTS)


def scene_xml(robot: str, num_vases: int) -> str:
    """The MJCF of a two-robot scene with ``num_vases`` vases (goals and hazards live in numpy).

    Vases are compiled with gravity compensation only so that MuJoCo keeps the machinery for it;
    the env sets it to 0 and turns it on just for vases it freezes while they rest (see env.py).
    """
    if robot not in ROBOTS:
        raise ValueError(f"unknown robot {robot!r}; expected one of {sorted(ROBOTS)}")
    ant = robot == "Ant"
    head, body, sensors, actuators = ((_ANT_HEAD, _ant_body, _ant_sensors, _ant_actuators) if ant else
                                      (_POINT_HEAD, _point_body, _point_sensors, _point_actuators))
    # The Ant's floor has conaffinity 3 in Safety-Gymnasium's ant.xml; the Point's the default 1.
    floor_affinity = ' conaffinity="3"' if ant else ""
    vases = "".join(f"""
    <body name="vase{k}" pos="0 0 {VASE_SIZE - VASE_SINK:g}" gravcomp="1">
      <freejoint name="vase{k}"/>
      <geom name="vase{k}" type="box" size="{VASE_SIZE:g} {VASE_SIZE:g} {VASE_SIZE:g}" density="0.001"
            rgba="0 1 1 1"/>
    </body>""" for k in range(num_vases))
    return f"""<mujoco model="mosdb_{robot.lower()}_multigoal">
  <compiler angle="radian" inertiafromgeom="true"/>{head}
  <worldbody>
    <geom name="floor" type="plane" size="3.5 3.5 0.1" condim="6"{floor_affinity}/>{body(0)}{body(1)}{vases}
  </worldbody>
  <sensor>{sensors(0)}{sensors(1)}
  </sensor>
  <actuator>{actuators(0)}{actuators(1)}
  </actuator>
</mujoco>
"""
