"""The physics model of the navigation task, composed with ``mujoco.MjSpec``.

The model holds a disc robot (slide x, slide y, hinge yaw, driven by writing
joint velocities), four wall slots and a fixed number of box and cylinder
obstacle slots. A reset moves obstacles by writing model fields (``body_pos``,
``body_quat``, ``geom_size`` and the geom bounding volumes); unused slots are
parked below the floor, removed from collisions and from the laser's geom
group, so one compiled model serves every arena.

Each slot is its own static body with one geom at its origin, compiled at the
largest size it may take. Ray casting culls with per-body bounding-volume
trees built at compile time: moving a body keeps its tree valid (it lives in
the body frame) and shrinking a geom inside a larger tree stays conservative,
whereas moving geoms of the world body would leave its tree stale.

The robot is kinematic (its pose is written, never integrated by the solver).
Its geom has a sensing margin with an equal gap: obstacles within the margin
produce inactive contacts that report the clearance (``contact.dist``), and a
negative clearance is a collision: a contact is a range sensor, not a bumper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from bcf_trl.envs.navigation.arena import MAX_BOXES, MAX_CYLINDERS, Layout

OBSTACLE_HEIGHT = 0.5
WALL_THICKNESS = 0.1
LASER_GROUP = 0  # walls and active obstacles: what the laser sees
ROBOT_GROUP = 1
PARKED_GROUP = 3  # unused slots, invisible to the laser
_PARK_Z = -50.0
# Compile-time extent of every slot: the largest half-size any obstacle or wall may take.
MAX_HALF_EXTENT = 12.0


@dataclass(frozen=True)
class SceneIndex:
    """Ids of the model elements the task writes or reads.

    Attributes:
        robot_body: body id of the robot (excluded from its own laser).
        robot_geom: geom id of the robot disc.
        walls: [4] geom ids of the walls (+x, -x, +y, -y).
        boxes: [MAX_BOXES] geom ids of the box slots.
        cylinders: [MAX_CYLINDERS] geom ids of the cylinder slots.
        wall_bodies, box_bodies, cylinder_bodies: the bodies carrying those geoms.
    """

    robot_body: int
    robot_geom: int
    walls: np.ndarray
    boxes: np.ndarray
    cylinders: np.ndarray
    wall_bodies: np.ndarray
    box_bodies: np.ndarray
    cylinder_bodies: np.ndarray


def build_model(
    robot_radius: float, laser_height: float, timestep: float, sensing_margin: float
) -> tuple[mujoco.MjModel, SceneIndex]:
    """Compiles the navigation model.

    Args:
        robot_radius: radius of the robot disc in metres.
        laser_height: height of the laser origin above the floor.
        timestep: the model's time step in seconds (the control period).
        sensing_margin: clearance in metres below which obstacles are reported
            as (inactive) contacts with their distance.

    Returns:
        The compiled model and the ids of its writable elements.
    """
    spec = mujoco.MjSpec()
    spec.modelname = "pointgoal_nav"
    spec.option.timestep = timestep
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    # Obstacles move between episodes, so the compile-time bounding-volume tree
    # of the world body would go stale: collide by broadphase + narrowphase only.
    spec.option.disableflags = int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)

    world = spec.worldbody
    for name in ("wall_px", "wall_nx", "wall_py", "wall_ny"):
        world.add_body(name=name).add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[MAX_HALF_EXTENT, MAX_HALF_EXTENT, OBSTACLE_HEIGHT / 2],
            group=LASER_GROUP,
            rgba=[0.45, 0.45, 0.5, 1.0],
        )
    for i in range(MAX_BOXES):
        world.add_body(name=f"box_{i}", pos=[0.0, 0.0, _PARK_Z]).add_geom(
            name=f"box_{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[MAX_HALF_EXTENT, MAX_HALF_EXTENT, OBSTACLE_HEIGHT / 2],
            group=PARKED_GROUP,
            contype=0,
            conaffinity=0,
            rgba=[0.7, 0.4, 0.3, 1.0],
        )
    for i in range(MAX_CYLINDERS):
        world.add_body(name=f"cylinder_{i}", pos=[0.0, 0.0, _PARK_Z]).add_geom(
            name=f"cylinder_{i}",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[MAX_HALF_EXTENT, OBSTACLE_HEIGHT / 2, 0.0],
            group=PARKED_GROUP,
            contype=0,
            conaffinity=0,
            rgba=[0.3, 0.5, 0.7, 1.0],
        )

    robot = world.add_body(name="robot", pos=[0.0, 0.0, 0.0])
    robot.add_joint(name="x", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1.0, 0.0, 0.0])
    robot.add_joint(name="y", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0.0, 1.0, 0.0])
    robot.add_joint(name="yaw", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 0.0, 1.0])
    robot.add_geom(
        name="robot",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[robot_radius, laser_height, 0.0],
        pos=[0.0, 0.0, laser_height],
        group=ROBOT_GROUP,
        margin=sensing_margin,
        gap=sensing_margin,
        rgba=[0.2, 0.7, 0.3, 1.0],
    )
    robot.add_site(name="laser", pos=[0.0, 0.0, laser_height])
    model = spec.compile()

    def gid(name: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)

    def bid(name: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)

    index = SceneIndex(
        robot_body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "robot"),
        robot_geom=gid("robot"),
        walls=np.array([gid(n) for n in ("wall_px", "wall_nx", "wall_py", "wall_ny")]),
        boxes=np.array([gid(f"box_{i}") for i in range(MAX_BOXES)]),
        cylinders=np.array([gid(f"cylinder_{i}") for i in range(MAX_CYLINDERS)]),
        wall_bodies=np.array([bid(n) for n in ("wall_px", "wall_nx", "wall_py", "wall_ny")]),
        box_bodies=np.array([bid(f"box_{i}") for i in range(MAX_BOXES)]),
        cylinder_bodies=np.array([bid(f"cylinder_{i}") for i in range(MAX_CYLINDERS)]),
    )
    return model, index


def _collides(model: mujoco.MjModel, body: int, geom: int, on: bool) -> None:
    # The broadphase filters on the body-level masks (compile-time ORs of its geoms'), so set both.
    flag = 1 if on else 0
    model.geom_contype[geom] = flag
    model.geom_conaffinity[geom] = flag
    model.body_contype[body] = flag
    model.body_conaffinity[body] = flag


def _place(model: mujoco.MjModel, body: int, geom: int, pos: tuple, yaw: float, half_extents: tuple, size: tuple) -> None:
    if max(half_extents[:2]) > MAX_HALF_EXTENT:
        raise ValueError(f"obstacle half extent {max(half_extents[:2])} exceeds MAX_HALF_EXTENT={MAX_HALF_EXTENT}")
    model.body_pos[body] = pos
    model.body_quat[body] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    model.geom_size[geom] = size
    # Geom bounding volumes are compile-time products; keep them in step with the new size.
    model.geom_aabb[geom] = (0.0, 0.0, 0.0, *half_extents)
    model.geom_rbound[geom] = math.sqrt(sum(h * h for h in half_extents))
    _collides(model, body, geom, True)
    model.geom_group[geom] = LASER_GROUP


def _park(model: mujoco.MjModel, body: int, geom: int) -> None:
    model.body_pos[body] = (0.0, 0.0, _PARK_Z)
    _collides(model, body, geom, False)
    model.geom_group[geom] = PARKED_GROUP


def apply_layout(model: mujoco.MjModel, index: SceneIndex, layout: Layout) -> None:
    """Writes a layout into the model's obstacle and wall slots (no recompilation).

    Args:
        model: the compiled navigation model.
        index: its element ids.
        layout: the obstacles and arena size to place.
    """
    hx, hy = layout.size[0] / 2, layout.size[1] / 2
    hz = OBSTACLE_HEIGHT / 2
    t = WALL_THICKNESS / 2
    walls = (
        ((hx + t, 0.0, hz), (t, hy + 2 * t, hz)),
        ((-hx - t, 0.0, hz), (t, hy + 2 * t, hz)),
        ((0.0, hy + t, hz), (hx + 2 * t, t, hz)),
        ((0.0, -hy - t, hz), (hx + 2 * t, t, hz)),
    )
    for body, geom, (pos, half) in zip(index.wall_bodies, index.walls, walls):
        _place(model, int(body), int(geom), pos, 0.0, half, half)
    for slot, (body, geom) in enumerate(zip(index.box_bodies, index.boxes)):
        if slot < len(layout.boxes):
            cx, cy, bx, by, yaw = layout.boxes[slot]
            _place(model, int(body), int(geom), (cx, cy, hz), float(yaw), (bx, by, hz), (bx, by, hz))
        else:
            _park(model, int(body), int(geom))
    for slot, (body, geom) in enumerate(zip(index.cylinder_bodies, index.cylinders)):
        if slot < len(layout.cylinders):
            cx, cy, radius = layout.cylinders[slot]
            _place(model, int(body), int(geom), (cx, cy, hz), 0.0, (radius, radius, hz), (radius, hz, 0.0))
        else:
            _park(model, int(body), int(geom))
