"""The MJCF of the quadruped and its world, built from a :class:`~prefevo.task.Task`.

Section 2.1.1 of the paper: a torso and four legs, each on a one-degree-of-freedom
hinge whose axis makes the leg sweep through the vertical plane along the torso's
diagonal, so that the robot has a holonomic drive. Each motor moves its joint
through [-45 deg, +45 deg]. The calibration of every number here is explained in
docs/worlds.md.
"""

from __future__ import annotations

import math
from functools import lru_cache

import mujoco

from prefevo.robot.parameters import (
    DEFAULT_ROBOT,
    LEG_CORNERS,
    LEG_NAMES,
    RobotParameters,
)
from prefevo.robot.sensors import rangefinder_geometry
from prefevo.task import Task


def leg_axis(corner: tuple[float, float]) -> tuple[float, float, float]:
    """Hinge axis of the leg at ``corner``: horizontal, perpendicular to the diagonal.

    Turning about it sweeps the leg through the vertical plane that contains the
    torso's diagonal through that corner (paper, Fig. 1b.a).
    """
    cx, cy = corner
    norm = math.hypot(cx, cy)
    return (-cy / norm, cx / norm, 0.0)


def build_mjcf(
    task: Task, robot: RobotParameters = DEFAULT_ROBOT, native_rangefinders: bool = False
) -> str:
    """The MJCF XML of the floor, the task's obstacles, the light and the robot.

    With ``native_rangefinders`` and a robot with rays, the torso also carries MuJoCo's
    own ``rangefinder`` sensor for each ray (:func:`native_rangefinder_sites`), after
    the touch sensors, whose addresses stay where they are. The model prefevo
    simulates (:func:`build_model`) carries none: its rays are read analytically from
    the obstacle boxes (:func:`prefevo.robot.sensors.rangefinders`), which MuJoCo's
    sensor does not do (docs/measurements/rangefinders.md); without rays, or without
    ``native_rangefinders``, the XML is the simulated one, character for character.
    """
    hx, hy, hz = robot.torso_half
    standing_height = robot.leg_length + robot.foot_radius + 0.005
    heading = task.start_heading_rad
    # MuJoCo quaternion for a rotation of `heading` about +z (counter-clockwise).
    quat = f"{math.cos(heading / 2)!r} 0 0 {math.sin(heading / 2)!r}"
    rng = robot.motor_range_deg
    legs = []
    for name, corner in zip(LEG_NAMES, LEG_CORNERS, strict=True):
        px, py = corner[0] * hx, corner[1] * hy
        ax, ay, az = leg_axis(corner)
        foot_z = -robot.leg_length
        legs.append(
            f"""
      <body name="{name}" pos="{px!r} {py!r} {-hz!r}">
        <joint name="{name}_hip" type="hinge" axis="{ax!r} {ay!r} {az!r}"
               range="{-rng!r} {rng!r}" damping="{robot.joint_damping!r}"/>
        <geom name="{name}_leg" type="capsule" fromto="0 0 0 0 0 {foot_z!r}"
              size="{robot.leg_radius!r}" mass="{robot.leg_mass!r}"/>
        <geom name="{name}_foot" type="sphere" pos="0 0 {foot_z!r}"
              size="{robot.foot_radius!r}" mass="0.01" rgba="0.9 0.4 0.2 1"/>
        <site name="{name}_touch" type="sphere" pos="0 0 {foot_z!r}"
              size="{robot.foot_radius * 1.1!r}"/>
      </body>"""
        )
    obstacles = "\n".join(
        f'    <geom name="obstacle_{i}" type="box" pos="{b.center[0]!r} {b.center[1]!r} '
        f'{b.half_size[2]!r}" size="{b.half_size[0]!r} {b.half_size[1]!r} {b.half_size[2]!r}" '
        f'rgba="0.55 0.55 0.6 1"/>'
        for i, b in enumerate(task.obstacles)
    )
    # the motors' lag, where there is one: MuJoCo's exact first-order filter on ctrl
    lag = f' timeconst="{robot.motor_timeconst!r}"' if robot.motor_timeconst > 0 else ""
    actuators = "\n".join(
        f'    <position name="{name}_motor" joint="{name}_hip" kp="{robot.motor_kp!r}" '
        f'kv="0"{lag} ctrlrange="{-math.radians(rng)!r} {math.radians(rng)!r}" '
        f'forcerange="{-robot.motor_force!r} {robot.motor_force!r}"/>'
        for name in LEG_NAMES
    )
    touches = "\n".join(
        f'    <touch name="{name}_touch" site="{name}_touch"/>' for name in LEG_NAMES
    )
    ray_sites = ray_sensors = ""
    if native_rangefinders and robot.n_rangefinders:
        sites = native_rangefinder_sites(robot)
        ray_sites = "".join(
            f'\n      <site name="{name}" type="sphere" pos="{px!r} {py!r} {pz!r}" '
            f'zaxis="{zx!r} {zy!r} 0" size="0.02" rgba="0.9 0.2 0.2 1"/>'
            for name, (px, py, pz), (zx, zy) in sites
        )
        ray_sensors = "".join(
            f'\n    <rangefinder name="{name}" site="{name}" cutoff="{robot.rangefinder_range!r}"/>'
            for name, _, _ in sites
        )
    tx, ty = task.target
    return f"""<mujoco model="prefevo_quadruped">
  <compiler angle="degree"/>
  <option timestep="{robot.timestep!r}" integrator="implicitfast"/>
  <default>
    <geom friction="{robot.friction!r} 0.01 0.001" condim="3"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="50 50 0.1" rgba="0.8 0.85 0.8 1"/>
{obstacles}
    <geom name="light" type="sphere" pos="{tx!r} {ty!r} 0.15" size="0.15"
          contype="0" conaffinity="0" rgba="1 0.9 0.2 1"/>
    <body name="torso" pos="{task.start[0]!r} {task.start[1]!r} {standing_height + hz!r}"
          quat="{quat}">
      <freejoint name="root"/>
      <geom name="torso" type="box" size="{hx!r} {hy!r} {hz!r}" mass="{robot.torso_mass!r}"
            rgba="0.2 0.4 0.8 1"/>
      <site name="heading" type="box" pos="0 {hy!r} 0" size="0.05 0.05 0.05"/>{ray_sites}
{"".join(legs)}
    </body>
  </worldbody>
  <actuator>
{actuators}
  </actuator>
  <sensor>
{touches}{ray_sensors}
  </sensor>
</mujoco>
"""


def native_rangefinder_sites(
    robot: RobotParameters,
) -> list[tuple[str, tuple[float, float, float], tuple[float, float]]]:
    """Where MuJoCo's own rangefinders sit on the torso, one a ray: ``(name, pos,
    zaxis)`` in the torso frame. Each site is at the ray's point on the torso's side
    (its direction times ``to_side``, :func:`prefevo.robot.sensors.rangefinder_geometry`)
    at ``rangefinder_height``, and its z axis, along which the sensor measures, is the
    ray's direction in the torso's plane. Named ``ray_0``, ``ray_1``, ... in the
    order of ``rangefinder_angles_deg``."""
    directions, to_side = rangefinder_geometry(
        robot.rangefinder_angles_deg, (robot.torso_half[0], robot.torso_half[1])
    )
    return [
        (
            f"ray_{k}",
            (
                float(directions[k, 0] * to_side[k]),
                float(directions[k, 1] * to_side[k]),
                float(robot.rangefinder_height),
            ),
            (float(directions[k, 0]), float(directions[k, 1])),
        )
        for k in range(robot.n_rangefinders)
    ]


@lru_cache(maxsize=16)
def _compile(xml: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(xml)


def build_model(task: Task, robot: RobotParameters = DEFAULT_ROBOT) -> mujoco.MjModel:
    """The compiled MjModel (cached per task and robot; do not modify it)."""
    return _compile(build_mjcf(task, robot))
