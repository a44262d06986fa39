"""The G1 as it looks: Unitree's meshes on a drawing-only copy of rgmt's physics model.

The physics model (``assets/g1.xml``) keeps its primitive collision geometry and draws itself as
capsules and boxes; loading meshes there would slow every env build and every exported model for
nothing the simulation reads. Everything that draws the robot (offscreen frames, videos, the
MuJoCo viewer, the web viewer) instead builds :func:`visual_model`: the same scene with the
primitive visual geoms replaced by Unitree's meshes (``assets/meshes/``, decimated by
``tools/build_g1_meshes.py``, BSD-3-Clause: ``assets/meshes/LICENSE``). Bodies, joints, masses and
contact geoms are untouched, so a state of the physics model (``qpos``) poses it exactly:
:class:`VisualPose` copies one across and runs the kinematics.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from rgmt.robot import g1

__all__ = ["MESHES", "mesh_dir", "visual_spec", "visual_model", "VisualPose", "same_physics"]

VISUAL_GROUP = 2  # the group of the physics model's primitive visual geoms (class "visual")
_TONES = {"dark": (0.2, 0.2, 0.21, 1.0), "light": (0.7, 0.7, 0.72, 1.0)}  # Unitree's two colours


@dataclass(frozen=True)
class MeshPart:
    """One visual mesh: its file, the body it rides on, its pose in that body's frame, its colour."""

    file: str
    body: str
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tone: str = "light"


def _limb(side: str) -> list[MeshPart]:
    s = side
    dark = {"hip_pitch_link", "ankle_roll_link"}
    links = ["hip_pitch_link", "hip_roll_link", "hip_yaw_link", "knee_link", "ankle_pitch_link", "ankle_roll_link",
             "shoulder_pitch_link", "shoulder_roll_link", "shoulder_yaw_link", "elbow_link", "wrist_roll_link",
             "wrist_pitch_link", "wrist_yaw_link"]
    parts = [MeshPart(f"{s}_{n}.stl", f"{s}_{n}", tone="dark" if n in dark else "light") for n in links]
    # the rubber hand sits on the wrist yaw link (Unitree's g1_29dof_rev_1_0.xml)
    parts.append(MeshPart(f"{s}_rubber_hand.stl", f"{s}_wrist_yaw_link", (0.0415, 0.003 if s == "left" else -0.003, 0.0)))
    return parts


# Placements are Unitree's (g1_29dof_rev_1_0.xml, unitreerobotics/unitree_ros): each link's mesh in
# its own body frame, the logo and head on the torso 0.044 m below its frame.
MESHES: tuple[MeshPart, ...] = (
    MeshPart("pelvis.stl", "pelvis", tone="dark"),
    MeshPart("pelvis_contour_link.stl", "pelvis"),
    *_limb("left"),
    *_limb("right"),
    MeshPart("waist_yaw_link_rev_1_0.stl", "waist_yaw_link"),
    MeshPart("waist_roll_link_rev_1_0.stl", "waist_roll_link"),
    MeshPart("torso_link_rev_1_0.stl", "torso_link"),
    MeshPart("logo_link.stl", "torso_link", (0.0039635, 0.0, -0.044), "dark"),
    MeshPart("head_link.stl", "torso_link", (0.0039635, 0.0, -0.044), "dark"),
)


def mesh_dir() -> Path:
    """Where the shipped meshes are (inside the installed package)."""
    return Path(str(resources.files("rgmt.robot") / "assets" / "meshes"))


def visual_spec(xml_path: str | Path | None = None) -> mujoco.MjSpec:
    """The scene as an ``MjSpec`` with meshes in place of the primitive visual geoms (not compiled).

    ``xml_path`` is a G1 scene whose bodies carry rgmt's (or Unitree's) names; default: rgmt's.
    """
    path = Path(xml_path) if xml_path is not None else g1.default_model_path()
    spec = mujoco.MjSpec.from_file(str(path))
    folder = mesh_dir()
    missing = [m.file for m in MESHES if not (folder / m.file).is_file()]
    if missing:
        raise FileNotFoundError(f"{folder}: visual meshes missing ({', '.join(missing[:3])}...); reinstall rgmt")
    bodies = {b.name: b for b in spec.bodies}
    absent = sorted({m.body for m in MESHES} - set(bodies))
    if absent:
        raise ValueError(f"{path}: no bodies {absent}, so the G1's meshes have nowhere to go")
    for geom in list(spec.geoms):
        if geom.group == VISUAL_GROUP and geom.contype == 0 and geom.conaffinity == 0:
            spec.delete(geom)
    # a 2048 shadow map instead of the scene's 4096: a third less time a frame in software GL, edges hardly softer
    spec.visual.quality.shadowsize = min(spec.visual.quality.shadowsize, 2048)
    for tone, rgba in _TONES.items():
        spec.add_material(name=f"g1_mesh_{tone}", rgba=list(rgba), specular=0.4, shininess=0.4)
    for part in MESHES:
        name = part.file.removesuffix(".stl")
        if spec.mesh(name) is None:
            spec.add_mesh(name=name, file=str(folder / part.file))
        bodies[part.body].add_geom(
            type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, pos=list(part.pos), group=VISUAL_GROUP,
            contype=0, conaffinity=0, density=0.0, mass=0.0, material=f"g1_mesh_{part.tone}",
        )
    return spec


@lru_cache(maxsize=4)
def _compiled(xml: str) -> mujoco.MjModel:
    return visual_spec(xml or None).compile()


def visual_model(xml_path: str | Path | None = None) -> mujoco.MjModel:
    """A fresh copy of the drawing model (compiled once per scene file and cached)."""
    import copy

    return copy.deepcopy(_compiled(str(xml_path) if xml_path is not None else ""))


def same_physics(a: mujoco.MjModel, b: mujoco.MjModel) -> list[str]:
    """What differs between two models in what the simulation reads: bodies, masses, inertias,
    joints and the geoms that take part in contact. Empty when they simulate alike."""
    diffs: list[str] = []
    for field in ("nbody", "njnt", "nq", "nv", "nu"):
        if getattr(a, field) != getattr(b, field):
            diffs.append(f"{field}: {getattr(a, field)} vs {getattr(b, field)}")
    if diffs:
        return diffs
    names = lambda m: [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(m.nbody)]  # noqa: E731
    if names(a) != names(b):
        diffs.append("body names differ")
    for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat", "body_pos", "body_quat",
                  "jnt_axis", "jnt_range", "dof_armature", "dof_damping", "actuator_gainprm", "actuator_biasprm"):
        if not np.array_equal(getattr(a, field), getattr(b, field)):
            diffs.append(field)

    def contact_geoms(m):
        ids = [i for i in range(m.ngeom) if m.geom_contype[i] or m.geom_conaffinity[i]]
        return {f: getattr(m, f)[ids] for f in ("geom_bodyid", "geom_type", "geom_size", "geom_pos", "geom_quat",
                                                  "geom_friction", "geom_condim", "geom_priority", "geom_contype",
                                                  "geom_conaffinity", "geom_solref", "geom_solimp", "geom_margin")}

    ga, gb = contact_geoms(a), contact_geoms(b)
    if len(ga["geom_type"]) != len(gb["geom_type"]):
        diffs.append(f"contact geoms: {len(ga['geom_type'])} vs {len(gb['geom_type'])}")
    else:
        diffs += [f for f in ga if not np.array_equal(ga[f], gb[f])]
    for field in ("timestep", "gravity", "impratio", "iterations"):
        if not np.array_equal(getattr(a.opt, field), getattr(b.opt, field)):
            diffs.append(f"opt.{field}")
    return diffs


class VisualPose:
    """Poses the drawing model from a physics state: ``pose(qpos)`` returns the posed ``MjData``.

    Only kinematics run (plus the centre of mass and cameras, which the ``trackcom`` tracking
    camera needs), so posing costs microseconds beside a frame's rendering.
    """

    def __init__(self, model: mujoco.MjModel | None = None):
        self.model = model if model is not None else visual_model()
        self.data = mujoco.MjData(self.model)

    def pose(self, qpos: np.ndarray) -> mujoco.MjData:
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        return self.data
