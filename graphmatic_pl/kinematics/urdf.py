"""URDF in and out: a serial chain of a URDF as a D-H family, and a family's configuration as a mesh-free URDF.

* :func:`read_urdf` parses the file (``xml.etree``; no new dependency) and :meth:`UrdfModel.chain` walks from a
  base link to a tip link. :class:`UrdfChain` is that chain's forward kinematics in float64, the walk the checks
  trust (pytorch_kinematics' URDF loader rounds joint origins to float32).
* :func:`dh_from_chain` extracts standard D-H rows from the joint axes at the zero configuration by the
  common-normal construction (parallel, intersecting and coincident axes included); what D-H cannot express goes
  into the family's ``base`` and ``tool``. Each D-H axis points the URDF axis's way, so the family's joint angles
  are the URDF's joint values (same zero, same direction; the D-H offset is in ``theta_off``).
* :func:`family_from_urdf` makes the family (``scale`` sampling) and accepts it only when its forward kinematics
  matches the URDF walk within 1e-9 m and 1e-9 rad on 1,000 random joint vectors.
* :func:`write_urdf` writes one configuration of a family: links ``base_link``, ``link_1`` ... ``link_n``,
  ``tool0``; a capsule (a cylinder and two spheres, URDF has no capsule element) around every link segment of the
  collision model (:mod:`graphmatic_pl.data.collision`), of the link's radius.
"""

from __future__ import annotations

import json
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics.dh import dh_frames
from graphmatic_pl.kinematics.family import MAX_TURNS, DHTable, Family, JointSpec, transform_matrix, xyz_rpy
from graphmatic_pl.kinematics.inertia import BodyInertia, combine, inertia_entries, inertia_matrix
from graphmatic_pl.kinematics.shapes import Shape, Visual, frame_along, mesh_capsule

__all__ = ["UrdfJoint", "UrdfCollision", "UrdfModel", "UrdfChain", "read_urdf", "dh_from_chain", "chain_bodies",
           "chain_shapes", "chain_inertias", "chain_visuals", "family_from_urdf", "family_yaml", "robot_frames",
           "write_urdf", "urdf_text", "FK_TOLERANCE", "COLLISION_MODELS"]

#: Accepting an extracted family: its FK against the URDF walk's, metres and radians, on CHECK_SAMPLES vectors.
FK_TOLERANCE = 1e-9
CHECK_SAMPLES = 1000
#: Effort and velocity of an exported joint's <limit> where the family has none (a family from a URDF keeps the
#: URDF's): 0 would stop MoveIt's time parameterisation.
_PLACEHOLDER = "1.0"
_SUPPORTED = ("revolute", "continuous", "prismatic", "fixed")
_EPS = 1e-9  # common normals shorter than this (metres) count as intersecting axes
#: Axes closer than this (the sine of their angle) are parallel. Nearer 1e-8 the closest points of two lines are lost
#: to round-off; a tilt the parallel construction leaves out makes the FK check fail and names the joint.
_PARALLEL = 1e-7
#: The largest magnitude a URDF number may have (metres, radians).
_LARGEST = 1e6
#: A common normal this many times longer than the whole chain is refused: nearly parallel axes, ill-conditioned.
_ILL_CONDITIONED = 10.0
#: The xacro namespace, as ElementTree spells its tags (``<xacro:macro>``).
_XACRO = "{http://www.ros.org/wiki/xacro}"
#: The ``<collision><geometry>`` elements read (``capsule``: Drake's and Gazebo's extension, which
#: pytorch_kinematics' parser reads too).
_GEOMETRIES = ("box", "cylinder", "sphere", "capsule", "mesh")
#: Where a cylinder and two spheres of its radius at its ends (how :func:`urdf_text` writes a capsule) are read back
#: as one capsule: their centres within this of the cylinder's ends, radii within it of each other (metres).
_CAPSULE_MATCH = 1e-9
#: How ``from-urdf`` models collisions: the URDF's own shapes, or capsules around the D-H segments.
COLLISION_MODELS = ("urdf", "capsules")


@dataclass(frozen=True)
class UrdfJoint:
    """One ``<joint>``: origin (xyz, rpy), unit axis, limits (radians) and whether it mimics another."""

    name: str
    type: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float | None
    upper: float | None
    mimic: bool
    #: The ``<limit>``'s effort (N m) and velocity (rad/s) where it gives them.
    effort: float | None = None
    velocity: float | None = None

    def origin(self) -> np.ndarray:
        return transform_matrix(self.xyz, self.rpy)


@dataclass(frozen=True)
class UrdfCollision:
    """One ``<collision>`` element of a link: its origin in the link's frame and its geometry.

    ``kind`` is box, cylinder, sphere, capsule or mesh; ``size`` the box's edges or the mesh's ``scale``; ``file``
    the mesh's ``filename`` as written.
    """

    link: str
    kind: str
    origin: np.ndarray
    size: tuple[float, ...] = ()
    radius: float = 0.0
    length: float = 0.0
    file: str | None = None


@dataclass(frozen=True)
class UrdfModel:
    """The links and joints of a URDF file, and each link's collision elements."""

    name: str
    links: tuple[str, ...]
    joints: tuple[UrdfJoint, ...]
    source: str
    #: The file's path, where mesh file names are resolved from.
    path: Path | None = None
    #: ``(link, k, element)``: each link's ``<collision>`` elements, as XML (read by :meth:`collisions_of`).
    collision_elements: tuple = ()
    #: ``(link, element)``: each link's ``<inertial>``, as XML (read by :meth:`inertials_of`).
    inertial_elements: tuple = ()
    #: ``(link, k, element)``: each link's ``<visual>`` elements, as XML (read by :meth:`visuals_of`).
    visual_elements: tuple = ()

    def visuals_of(self, links) -> tuple[UrdfCollision, ...]:
        """The ``<visual>`` elements of ``links``, read as :meth:`collisions_of` reads collisions (materials are not
        kept)."""
        return tuple(_collision(self.source, link, k, element, "visual") for link, k, element in self.visual_elements
                     if link in links)

    def inertials_of(self, links) -> list[tuple[str, float, np.ndarray, np.ndarray]]:
        """``(link, mass, origin, inertia)`` of the ``<inertial>`` of each of ``links`` that has one: kg, its
        centre-of-mass frame in the link's (4x4), its inertia about that centre along that frame's axes (3x3).

        Raises:
            UserInputError: a mass that is not > 0, an inertia without its six entries.
        """
        out = []
        for link, element in self.inertial_elements:
            if link not in links:
                continue
            where = f"link '{link}' inertial"
            origin = element.find("origin")
            matrix = transform_matrix(
                _numbers(self.source, origin.get("xyz") if origin is not None else None, f"{where} origin xyz",
                         (0.0,) * 3),
                _numbers(self.source, origin.get("rpy") if origin is not None else None, f"{where} origin rpy",
                         (0.0,) * 3))
            mass_element, inertia_element = element.find("mass"), element.find("inertia")
            if mass_element is None or inertia_element is None:
                raise UserInputError(f"{self.source}: {where}: expected <mass value> and <inertia ixx ... izz>")
            mass = _numbers(self.source, mass_element.get("value"), f"{where} mass", (0.0,))[0]
            if mass < 0:
                raise UserInputError(f"{self.source}: {where}: mass {mass:g}: expected a mass >= 0 (kg)")
            keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
            entries = [_numbers(self.source, inertia_element.get(key, "0"), f"{where} inertia {key}", (0.0,))[0]
                       for key in keys]
            inertia = inertia_matrix(entries)
            if np.linalg.eigvalsh(inertia).min() < -1e-12 * max(1.0, float(np.abs(inertia).max())):
                raise UserInputError(f"{self.source}: {where}: inertia {entries}: expected a positive semi-definite "
                                     "inertia (ixx, ixy, ixz, iyy, iyz, izz)")
            if mass > 0:  # a massless link (a frame) adds nothing
                out.append((link, mass, matrix, inertia))
        return out

    def collisions_of(self, links) -> tuple[UrdfCollision, ...]:
        """The ``<collision>`` elements of ``links``, read and checked (in the file's order).

        Raises:
            UserInputError: an element without a geometry, of another geometry, or of sizes that are not > 0.
        """
        return tuple(_collision(self.source, link, k, element) for link, k, element in self.collision_elements
                     if link in links)

    @property
    def collisions(self) -> tuple[UrdfCollision, ...]:
        """Every link's ``<collision>`` elements, read and checked."""
        return self.collisions_of(set(self.links))

    def chain(self, base: str, tip: str) -> UrdfChain:
        """The joints from link ``base`` down to link ``tip``.

        Raises:
            UserInputError: a link is unknown, the tip is not below the base (it is on another branch), or a joint
                on the way is floating, planar or a mimic joint.
        """
        for role, link in (("--base", base), ("--tip", tip)):
            if link not in self.links:
                raise UserInputError(f"{self.source}: {role} link '{link}' does not exist (links: "
                                     f"{', '.join(self.links)})")
        by_child = {j.child: j for j in self.joints}

        def above(link: str) -> list[str]:
            """``link`` and the links above it, up to the root."""
            out, seen = [link], {link}
            while link in by_child:
                link = by_child[link].parent
                if link in seen:
                    raise UserInputError(f"{self.source}: the joints above link '{out[0]}' form a loop through link "
                                         f"'{link}'; expected a tree")
                out.append(link)
                seen.add(link)
            return out

        # Through the lowest common ancestor: up from the base by fixed joints only (a frame such as ROS's `base`,
        # hung below `base_link`), then down to the tip.
        over_base, over_tip = above(base), above(tip)
        common = next((link for link in over_tip if link in set(over_base)), None)
        if common is None:
            raise UserInputError(f"{self.source}: links '{base}' and '{tip}' are in different trees; expected two "
                                 "links of one robot")
        up = [by_child[link] for link in over_base[:over_base.index(common)]]
        moving_up = [j.name for j in up if j.type != "fixed"]
        if moving_up:
            raise UserInputError(f"{self.source}: tip link '{tip}' is not below base link '{base}', and between "
                                 f"'{base}' and their common ancestor '{common}' joint '{moving_up[0]}' moves; "
                                 "expected a serial chain from base to tip (a base that hangs below the common "
                                 "ancestor by fixed joints only is taken)")
        start = np.eye(4)
        for joint in reversed(up):  # the base's pose in the common ancestor's frame
            start = start @ joint.origin()
        path = [by_child[link] for link in over_tip[:over_tip.index(common)]]
        path.reverse()
        for joint in path:
            if joint.mimic:
                raise UserInputError(f"{self.source}: joint '{joint.name}' is a mimic joint; expected independent "
                                     "revolute joints between base and tip")
            if joint.type not in _SUPPORTED:
                raise UserInputError(f"{self.source}: joint '{joint.name}' is {joint.type}; expected revolute, "
                                     "continuous, prismatic or fixed joints between base and tip")
        if not any(j.type != "fixed" for j in path):
            raise UserInputError(f"{self.source}: no moving joint between '{base}' and '{tip}'")
        return UrdfChain(tuple(path), base, tip, tuple(map(tuple, np.linalg.inv(start))))


@dataclass(frozen=True)
class UrdfChain:
    """The joints between two links, with float64 forward kinematics."""

    joints: tuple[UrdfJoint, ...]
    base: str
    tip: str
    #: The pose of the first joint's parent link in the base link's frame (4 x 4): the identity where the base is
    #: that link; the inverse of the fixed joints from it down to the base where the base hangs below it.
    start: tuple = tuple(map(tuple, np.eye(4)))

    @property
    def moving(self) -> tuple[UrdfJoint, ...]:
        return tuple(j for j in self.joints if j.type != "fixed")

    @property
    def dof(self) -> int:
        return len(self.moving)

    def frames(self, q: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        """The joint frames (before each moving joint's rotation) and the tip's pose, in the base link's frame.

        Args:
            q: (B, n) joint values, radians (metres for a prismatic joint), float64.

        Returns:
            ``(joint_frames, tip)``: ``joint_frames[i]`` (B, 4, 4) is moving joint i's frame, whose ``axis`` the
            joint turns about (slides along); ``tip`` (B, 4, 4).
        """
        size = q.shape[0]
        pose = torch.tensor(self.start, dtype=torch.float64).expand(size, 4, 4)
        out, k = [], 0
        for joint in self.joints:
            pose = pose @ torch.from_numpy(joint.origin())
            if joint.type != "fixed":
                out.append(pose)
                axis = torch.tensor(joint.axis, dtype=torch.float64)
                pose = pose @ (_axis_translation(axis, q[:, k]) if joint.type == "prismatic"
                               else _axis_rotation(axis, q[:, k]))
                k += 1
        return out, pose

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        """(B, 4, 4) poses of the tip in the base link's frame, float64."""
        return self.frames(q)[1]

    def limits(self) -> list[tuple[float, float]]:
        """Each moving joint's limits, radians, as the robot has them: a revolute joint's ``<limit>`` (a UR's
        +-2 pi, multi-turn, kept), [-pi, pi] (one periodic turn) for a continuous joint or for a range wider than
        :data:`~graphmatic_pl.kinematics.family.MAX_TURNS` turns (a URDF's way of writing "unlimited"); a prismatic
        joint's ``<limit>``, metres."""
        out = []
        for j in self.moving:
            if _one_turn(j):  # continuous, or "unlimited" in all but name (+-100 rad): one periodic turn
                out.append((-math.pi, math.pi))
            else:
                out.append((j.lower, j.upper))
        return out


def _one_turn(joint: UrdfJoint) -> bool:
    """Whether a URDF joint becomes one periodic turn: continuous, unlimited, or limited wider than
    :data:`~graphmatic_pl.kinematics.family.MAX_TURNS` turns."""
    if joint.type == "prismatic":
        return False
    return joint.type == "continuous" or joint.lower is None or joint.upper - joint.lower > MAX_TURNS * 2 * math.pi


def _axis_translation(axis: torch.Tensor, length: torch.Tensor) -> torch.Tensor:
    """(B, 4, 4) translations along the unit ``axis`` by ``length``, float64."""
    out = torch.eye(4, dtype=torch.float64).repeat(length.shape[0], 1, 1)
    out[:, :3, 3] = length[:, None] * axis
    return out


def _axis_rotation(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """(B, 4, 4) rotations about the unit ``axis`` by ``angle`` (Rodrigues), float64."""
    x, y, z = axis
    c, s = torch.cos(angle), torch.sin(angle)
    t = 1 - c
    rot = torch.stack([
        t * x * x + c, t * x * y - s * z, t * x * z + s * y,
        t * x * y + s * z, t * y * y + c, t * y * z - s * x,
        t * x * z - s * y, t * y * z + s * x, t * z * z + c,
    ], dim=-1).reshape(-1, 3, 3)
    out = torch.eye(4, dtype=torch.float64).repeat(angle.shape[0], 1, 1)
    out[:, :3, :3] = rot
    return out


def _numbers(source: str, text: str | None, where: str, default: tuple[float, ...]) -> tuple[float, ...]:
    """The numbers of an attribute (``default`` where it is missing), refused by name unless there are as many as
    ``default`` has, finite and of magnitude at most :data:`_LARGEST`."""
    if text is None:
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        values = ()
    if len(values) != len(default) or not all(math.isfinite(v) and abs(v) <= _LARGEST for v in values):
        raise UserInputError(f"{source}: {where} '{text}': expected {len(default)} numbers of magnitude at "
                             f"most {_LARGEST:g}")
    return values


def _collision(source: str, link: str, k: int, element: ET.Element, tag: str = "collision") -> UrdfCollision:
    """Link ``link``'s ``k``-th ``<collision>`` (or ``<visual>``: ``tag``) element, read (only where the chain's
    shapes are asked for: a gripper's finger beyond the tip is never read)."""
    where = f"link '{link}' {tag} {k}"
    origin = element.find("origin")
    matrix = transform_matrix(
        _numbers(source, origin.get("xyz") if origin is not None else None, f"{where} origin xyz", (0.0,) * 3),
        _numbers(source, origin.get("rpy") if origin is not None else None, f"{where} origin rpy", (0.0,) * 3))
    geometry = element.find("geometry")
    shapes = list(geometry) if geometry is not None else []
    if len(shapes) != 1 or shapes[0].tag not in _GEOMETRIES:
        raise UserInputError(f"{source}: {where}: expected <geometry> holding one of "
                             f"{', '.join(f'<{g}>' for g in _GEOMETRIES)}")
    shape, kind = shapes[0], shapes[0].tag

    def size(key: str, count: int = 1, default: str | None = None) -> tuple[float, ...]:
        text = shape.get(key, default)
        if text is None:
            raise UserInputError(f"{source}: {where}: <{kind}> without '{key}'")
        values = _numbers(source, text, f"{where} {kind} {key}", (0.0,) * count)
        if key == "scale":  # a mesh's scale may mirror it (a left finger's -1), not flatten it
            ok = all(v != 0 for v in values)
        else:
            ok = all(v > 0 for v in values) or (kind == "capsule" and key == "length" and values[0] == 0)
        if not ok:
            raise UserInputError(f"{source}: {where}: <{kind}> {key} '{text}': expected "
                                 + ("factors other than 0" if key == "scale" else "sizes > 0"))
        return values

    if kind == "box":
        return UrdfCollision(link, kind, matrix, size=size("size", 3))
    if kind == "sphere":
        return UrdfCollision(link, kind, matrix, radius=size("radius")[0])
    if kind == "mesh":
        if not shape.get("filename"):
            raise UserInputError(f"{source}: {where}: <mesh> without 'filename'")
        return UrdfCollision(link, kind, matrix, size=size("scale", 3, "1 1 1"), file=shape.get("filename"))
    return UrdfCollision(link, kind, matrix, radius=size("radius")[0], length=size("length")[0])


def read_urdf(path: str | Path) -> UrdfModel:
    """Parse a URDF file. Raises :class:`UserInputError` naming the file when it is missing, not XML or not a
    ``<robot>``, or when an element lacks what the URDF specification requires."""
    source = f"URDF '{path}'"
    path = Path(path)
    if not path.is_file():
        raise UserInputError(f"{source} does not exist")
    xacro = (f"{source} is a xacro file (a URDF macro); run xacro first: `xacro {path} > robot.urdf`, then give "
             "robot.urdf")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as err:
        if path.name.endswith(".xacro") or "xacro" in path.read_text(errors="replace")[:4000]:
            raise UserInputError(xacro) from None
        raise UserInputError(f"{source} is not XML ({err})") from None
    except (OSError, UnicodeDecodeError) as err:
        raise UserInputError(f"{source} is not readable ({err})") from None
    if any(element.tag.startswith(_XACRO) for element in root.iter()) or path.name.endswith(".xacro"):
        raise UserInputError(xacro)
    if root.tag != "robot":
        raise UserInputError(f"{source}: the root element is <{root.tag}>; expected <robot>")

    def numbers(text: str | None, where: str, default: tuple[float, ...]) -> tuple[float, ...]:
        return _numbers(source, text, where, default)

    links = tuple(link.get("name") for link in root.findall("link"))
    if not all(links):
        raise UserInputError(f"{source}: a <link> without a name")
    # each link's <collision> elements, read when the chain's shapes are asked for (UrdfModel.collisions_of)
    elements = tuple((link.get("name"), k, element) for link in root.findall("link")
                     for k, element in enumerate(link.findall("collision")))
    inertials = tuple((link.get("name"), link.find("inertial")) for link in root.findall("link")
                      if link.find("inertial") is not None)
    visuals = tuple((link.get("name"), k, element) for link in root.findall("link")
                    for k, element in enumerate(link.findall("visual")))
    joints, children = [], set()
    for element in root.findall("joint"):
        name = element.get("name")
        kind = element.get("type")
        parent, child = element.find("parent"), element.find("child")
        if not name or not kind or parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise UserInputError(f"{source}: a <joint> without a name, type, parent link or child link")
        if child.get("link") in children:
            raise UserInputError(f"{source}: link '{child.get('link')}' is the child of two joints; expected a tree")
        children.add(child.get("link"))
        origin = element.find("origin")
        xyz = numbers(origin.get("xyz") if origin is not None else None, f"joint '{name}' origin xyz", (0.0,) * 3)
        rpy = numbers(origin.get("rpy") if origin is not None else None, f"joint '{name}' origin rpy", (0.0,) * 3)
        axis_element = element.find("axis")
        axis = np.array(numbers(axis_element.get("xyz") if axis_element is not None else None,
                                f"joint '{name}' axis", (1.0, 0.0, 0.0)))
        if kind in ("revolute", "continuous", "prismatic"):
            if np.linalg.norm(axis) == 0:
                raise UserInputError(f"{source}: joint '{name}' has a zero axis")
            axis = axis / np.linalg.norm(axis)
        limit = element.find("limit")
        lower = upper = None
        effort = velocity = None
        if limit is not None:
            effort = numbers(limit.get("effort"), f"joint '{name}' limit effort", (0.0,))[0] if limit.get(
                "effort") else None
            velocity = numbers(limit.get("velocity"), f"joint '{name}' limit velocity", (0.0,))[0] if limit.get(
                "velocity") else None
        if limit is not None and kind in ("revolute", "prismatic"):
            lower = numbers(limit.get("lower"), f"joint '{name}' limit lower", (0.0,))[0] if limit.get("lower") else 0.0
            upper = numbers(limit.get("upper"), f"joint '{name}' limit upper", (0.0,))[0] if limit.get("upper") else 0.0
            if not lower < upper:
                raise UserInputError(f"{source}: joint '{name}' limits [{lower}, {upper}]: expected lower < upper")
        elif kind in ("revolute", "prismatic"):
            raise UserInputError(f"{source}: {kind} joint '{name}' has no <limit>")
        joints.append(UrdfJoint(name, kind, parent.get("link"), child.get("link"), xyz, rpy,
                                tuple(float(v) for v in axis), lower, upper, element.find("mimic") is not None,
                                effort, velocity))
    return UrdfModel(root.get("name", path.stem), links, tuple(joints), source, path, elements, inertials, visuals)


def chain_bodies(model: UrdfModel, chain: UrdfChain) -> dict[str, tuple[int, np.ndarray]]:
    """Every link that moves with a body of the chain: ``{link: (body, pose)}``, the pose (4x4) its frame's in the
    base link's frame at q = 0.

    Body 0 is the base link and every link joined to it by fixed joints (up or down the tree: ROS's `base`, a
    pedestal, a mounting plate); body i the child link of the chain's moving joint i and every link fixed below it
    or above it short of that joint (a tool flange, a camera mount). A link beyond another moving joint (a gripper's
    finger) belongs to no body.
    """
    index = {joint.name: k + 1 for k, joint in enumerate(chain.moving)}
    out = {chain.base: (0, np.eye(4))}
    todo = [chain.base]
    while todo:
        link = todo.pop()
        body, pose = out[link]
        for joint in model.joints:
            if joint.parent == link and joint.child not in out and (joint.type == "fixed" or joint.name in index):
                # at q = 0 a moving joint's child frame is its origin
                out[joint.child] = (body if joint.type == "fixed" else index[joint.name], pose @ joint.origin())
                todo.append(joint.child)
            elif joint.child == link and joint.parent not in out and joint.type == "fixed":
                out[joint.parent] = (body, pose @ np.linalg.inv(joint.origin()))
                todo.append(joint.parent)
    return out


def _mesh_file(model: UrdfModel, collision: UrdfCollision, mesh_dir: Path | None) -> Path:
    """The file of a ``<mesh filename>``: ``file://`` as it is, a relative name from the URDF's folder,
    ``package://PKG/REST`` from ``mesh_dir`` (``mesh_dir/PKG/REST`` or ``mesh_dir/REST``) or from a folder named PKG
    at or above the URDF's (a ROS package's layout: PKG/urdf/robot.urdf beside PKG/meshes)."""
    name = collision.file
    here = model.path.parent if model.path is not None else Path(".")
    candidates: list[Path] = []
    if name.startswith("package://"):
        package, _, rest = name[len("package://"):].partition("/")
        if mesh_dir is not None:
            candidates += [mesh_dir / package / rest, mesh_dir / rest]
        for folder in (here, *here.resolve().parents):
            if folder.name == package:
                candidates.append(folder / rest)
            candidates.append(folder / package / rest)
    elif name.startswith("file://"):
        candidates.append(Path(name[len("file://"):]))
    else:
        candidates += [here / name] + ([mesh_dir / name] if mesh_dir is not None else [])
    found = next((c for c in candidates if c.is_file()), None)
    if found is None:
        raise _UnreadableMesh(f"{model.source}: link '{collision.link}': mesh '{name}' not found (looked at "
                             f"{', '.join(str(c) for c in candidates[:3])}{' ...' if len(candidates) > 3 else ''}); "
                             "pass the folder that holds it with --mesh-dir, or --collision capsules")
    return found


def _placer(model: UrdfModel, chain: UrdfChain, frames: np.ndarray):
    """``(bodies, place)``: :func:`chain_bodies`, and ``place(link, origin)``, the body of a link's element (a
    collision, inertial or visual at ``origin`` in the link's frame) and its pose in that body's D-H frame
    (``frames`` (n + 1, 4, 4) at q = 0 in the base link's frame)."""
    bodies = chain_bodies(model, chain)
    inverse = np.linalg.inv(frames)

    def place(link: str, origin: np.ndarray) -> tuple[int, np.ndarray]:
        body, link_pose = bodies[link]
        return body, inverse[body] @ link_pose @ origin

    return bodies, place


def chain_shapes(model: UrdfModel, chain: UrdfChain, frames: np.ndarray,
                 mesh_dir: Path | None = None) -> tuple[Shape, ...]:
    """The chain's collision shapes, each on its body and posed in that body's D-H frame.

    Args:
        model: the URDF, with its links' ``<collision>`` elements.
        chain: the chain from its base link to its tip.
        frames: (n + 1, 4, 4) D-H frames 0..n at q = 0 in the base link's frame (the family's ``base`` times its
            D-H frames).
        mesh_dir: where ``package://`` meshes are looked for first.

    A mesh becomes the capsule of its vertices (:func:`~graphmatic_pl.kinematics.shapes.mesh_capsule`, the
    ``mesh`` extra); a cylinder with two spheres of its radius at its ends (:func:`urdf_text`'s way of writing a
    capsule) becomes that capsule again.

    Raises:
        UserInputError: a mesh file is missing or unreadable, or trimesh is not installed.
    """
    bodies, place = _placer(model, chain, frames)
    on_chain = list(model.collisions_of(bodies))
    placed = [place(c.link, c.origin) for c in on_chain]
    poses = [pose for _, pose in placed]
    # A cylinder with a sphere of its radius at each end, on its link (urdf_text's capsule): one capsule.
    capsules, used = set(), set()
    for k, collision in enumerate(on_chain):
        if collision.kind != "cylinder":
            continue
        found = []
        for z in (-collision.length / 2, collision.length / 2):
            end = poses[k] @ np.array([0.0, 0.0, z, 1.0])
            found.append(next((m for m, other in enumerate(on_chain)
                               if m not in used and m not in found and other.kind == "sphere"
                               and other.link == collision.link
                               and abs(other.radius - collision.radius) <= _CAPSULE_MATCH
                               and np.linalg.norm(poses[m][:, 3] - end) <= _CAPSULE_MATCH), None))
        if None not in found:
            capsules.add(k)
            used.update(found)
    shapes = []
    for k, collision in enumerate(on_chain):
        if k in used:
            continue
        body, pose = placed[k]
        kind = "capsule" if k in capsules else collision.kind
        if collision.kind == "mesh":
            path = _mesh_file(model, collision, mesh_dir)
            try:
                start, end, radius = mesh_capsule(str(path), tuple(collision.size))
            except ImportError:
                raise _UnreadableMesh(f"{model.source}: link '{collision.link}' has a mesh collision shape; reading "
                                      "it needs trimesh: pip install 'graphmatic-pl[mesh]' (or pass --collision "
                                      "capsules)") from None
            except ValueError as err:
                raise _UnreadableMesh(f"{model.source}: link '{collision.link}': mesh '{path}' is {err}") from None
            if not radius > 0:
                raise _UnreadableMesh(f"{model.source}: link '{collision.link}': mesh '{path}' has all its vertices "
                                      "at one point; expected a mesh of some size")
            pose = pose @ frame_along(start, end)
            length = float(np.linalg.norm(end - start))
            # a round mesh's capsule of no length is a sphere (what to-urdf writes, and reads back)
            kind = "capsule" if length > 1e-12 else "sphere"  # (the family file's rounding step)
            extra = {"radius": radius, "length": length, "source": collision.file}
        elif kind == "box":
            extra = {"size": tuple(collision.size)}
        else:
            extra = {"radius": collision.radius, "length": collision.length if kind != "sphere" else 0.0}
        shapes.append(Shape(body=body, kind=kind, pose=tuple(map(tuple, pose)), **extra))
    return tuple(shapes)


def chain_inertias(model: UrdfModel, chain: UrdfChain, frames: np.ndarray) -> tuple[BodyInertia, ...]:
    """The chain's masses, one per body that has any (:func:`~graphmatic_pl.kinematics.inertia.combine` of its
    links' ``<inertial>``), in that body's D-H frame; ``frames`` as :func:`chain_shapes` takes them."""
    bodies, place = _placer(model, chain, frames)
    parts: dict[int, list] = {}
    for link, mass, origin, inertia in model.inertials_of(bodies):
        body, pose = place(link, origin)
        parts.setdefault(body, []).append((mass, pose[:3, 3], pose[:3, :3] @ inertia @ pose[:3, :3].T))
    return tuple(combine(body, parts[body]) for body in sorted(parts))


def chain_visuals(model: UrdfModel, chain: UrdfChain, frames: np.ndarray) -> tuple[Visual, ...]:
    """The chain's ``<visual>`` elements, each on its body and posed in its D-H frame (``frames`` as
    :func:`chain_shapes` takes them); a mesh kept by its file name and scale."""
    bodies, place = _placer(model, chain, frames)
    out = []
    for element in model.visuals_of(bodies):
        body, pose = place(element.link, element.origin)
        pose = tuple(map(tuple, pose))
        if element.kind == "mesh":
            out.append(Visual(body, "mesh", pose, file=element.file, scale=tuple(element.size)))
        else:
            out.append(Visual(body, element.kind, pose, size=tuple(element.size), radius=element.radius,
                              length=element.length if element.kind != "sphere" else 0.0))
    return tuple(out)


def dh_from_chain(chain: UrdfChain) -> tuple[DHTable, np.ndarray, np.ndarray]:
    """Standard D-H rows of a URDF chain, and the fixed ``base`` and ``tool`` transforms around them.

    From the joint axes at q = 0, in the base link's frame: z_(i-1) is joint i's axis, pointing its way; x_i lies on
    the common normal of axes i and i+1 (for parallel axes the one through O_(i-1), so d_i = 0; for intersecting
    axes along z_(i-1) x z_i; for coincident axes x_(i-1)); O_i is where it meets axis i+1. Frame 0 sits on axis 1
    at the foot of the base origin with x_0 = x_1 (theta_off_1 = 0), frame n on axis n at the foot of the tip
    origin with x_n = x_(n-1). Then ``base = F_0`` and ``tool = F_n^-1 T_tip(0)``, and

        T_tip(q) = base A_1(q_1 + theta_off_1) ... A_n(q_n + theta_off_n) tool.

    Returns:
        ``(table, base, tool)``, ``base`` and ``tool`` 4x4 float64.
    """
    frames, tip = chain.frames(torch.zeros(1, chain.dof, dtype=torch.float64))
    points = [f[0, :3, 3].numpy() for f in frames]
    axes = [f[0, :3, :3].numpy() @ np.array(j.axis) for f, j in zip(frames, chain.moving)]
    z = [v / np.linalg.norm(v) for v in axes]
    n = len(z)
    tip = tip[0].numpy()

    def foot(point: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> np.ndarray:
        return origin + direction * float(direction @ (point - origin))

    origins: list[np.ndarray] = [foot(np.zeros(3), points[0], z[0])]
    xs: list[np.ndarray | None] = [None]
    for k in range(1, n):
        cross = np.cross(z[k - 1], z[k])
        sine = np.linalg.norm(cross)
        if sine > _PARALLEL:  # skew or intersecting: the closest points of the two lines
            # With the unit normal n = z_a x z_b / sine and w = p_b - o_a, the closest points are o_a + t z_a and
            # p_b + u z_b with t = ((w x z_b) . n) / sine, u = ((w x z_a) . n) / sine: one division by the sine,
            # not by its square (the textbook form's 1 - (z_a . z_b)², which put a 1e-6 rad tilt 1.7e-9 off).
            normal = cross / sine
            w = points[k] - origins[k - 1]
            t = float(np.cross(w, z[k]) @ normal) / sine
            u = float(np.cross(w, z[k - 1]) @ normal) / sine
            on_a, on_b = origins[k - 1] + t * z[k - 1], points[k] + u * z[k]
            gap = on_b - on_a
            xs.append(gap / np.linalg.norm(gap) if np.linalg.norm(gap) > _EPS else cross / sine)
            origins.append(on_b)
        else:  # parallel: the common normal through O_(k-1)
            w = points[k] - origins[k - 1]
            perp = w - z[k - 1] * float(z[k - 1] @ w)
            if np.linalg.norm(perp) > _EPS:
                xs.append(perp / np.linalg.norm(perp))
                origins.append(origins[k - 1] + perp)
            else:  # coincident
                xs.append(None)
                origins.append(origins[k - 1])
    first = next((x for x in xs[1:] if x is not None), None)
    if first is None:  # every axis coincides with the first: any x_0 perpendicular to it
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0][0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        first = np.cross(z[0], np.cross(helper, z[0]))
        first /= np.linalg.norm(first)
    xs[0] = xs[1] if n > 1 and xs[1] is not None else first
    for k in range(1, n):
        if xs[k] is None:
            xs[k] = xs[k - 1]
    # Frame n: on axis n at the foot of the tip's origin, x_n = x_(n-1), z_n = z_(n-1).
    origins.append(foot(tip[:3, 3], origins[n - 1], z[n - 1]))
    xs.append(xs[n - 1])
    z.append(z[n - 1])

    def frame(k: int) -> np.ndarray:
        out = np.eye(4)
        out[:3, 0], out[:3, 1], out[:3, 2], out[:3, 3] = xs[k], np.cross(z[k], xs[k]), z[k], origins[k]
        return out

    a, d, alpha, theta_off = (np.zeros(n) for _ in range(4))
    for i in range(1, n + 1):
        step = origins[i] - origins[i - 1]
        d[i - 1] = z[i - 1] @ step
        a[i - 1] = xs[i] @ step
        alpha[i - 1] = math.atan2(np.cross(z[i - 1], z[i]) @ xs[i], z[i - 1] @ z[i])
        theta_off[i - 1] = math.atan2(np.cross(xs[i - 1], xs[i]) @ z[i - 1], xs[i - 1] @ xs[i])
    size = sum(float(np.linalg.norm(j.xyz)) for j in chain.joints) + 1e-3
    for i in range(n):
        if max(abs(a[i]), abs(d[i])) > _ILL_CONDITIONED * size:
            raise UserInputError(
                f"joints '{chain.moving[i].name}' and '{chain.moving[min(i + 1, n - 1)].name}': a D-H row of "
                f"{max(abs(a[i]), abs(d[i])):.3g} m for a chain of {size:.3g} m (nearly parallel axes, whose common "
                "normal lies far away); expected axes either parallel or clearly not")
    # Exact zeros where the construction gives zero up to round-off, so that zero entries stay fixed under scaling.
    for values in (a, d, alpha, theta_off):
        values[np.abs(values) < 1e-12] = 0.0
    tool = np.linalg.inv(frame(n)) @ tip
    return DHTable(a=a, d=d, alpha=alpha, theta_off=theta_off), frame(0), tool


def robot_frames(family: Family, table: DHTable, theta: torch.Tensor) -> torch.Tensor:
    """(B, n + 2, 4, 4) float64: the D-H frames 0..n and the tool, in the robot base frame (``base``, ``tool``)."""
    frames = torch.from_numpy(family.base_matrix()) @ dh_frames(theta.double(), table)
    return torch.cat([frames, (frames[:, -1] @ torch.from_numpy(family.tool_matrix()))[:, None]], dim=1)


def _mismatch(family: Family, table: DHTable, chain: UrdfChain, q: torch.Tensor) -> str | None:
    """Which joint's axis (or the tool) differs first between the family and the URDF walk, or None."""
    frames = robot_frames(family, table, q)
    joint_frames, tip = chain.frames(q)
    for i, (joint, urdf_frame) in enumerate(zip(chain.moving, joint_frames)):
        axis = urdf_frame[:, :3, :3] @ torch.tensor(joint.axis, dtype=torch.float64)
        z, origin = frames[:, i, :3, 2], frames[:, i, :3, 3]
        offset = urdf_frame[:, :3, 3] - origin
        off_axis = offset - z * (offset * z).sum(-1, keepdim=True)
        if (axis - z).abs().max() > FK_TOLERANCE or off_axis.abs().max() > FK_TOLERANCE:
            return f"joint '{joint.name}' (joint {i + 1})"
    if (frames[:, -1] - tip).abs().max() > FK_TOLERANCE:
        return f"the tool (from the last joint to '{chain.tip}')"
    return None


def family_from_urdf(path: str | Path, base: str, tip: str, scale: tuple[float, float] = (1.0, 1.0),
                     name: str | None = None, link_radius: float = 0.05, seed: int = 0,
                     collision: str | None = None, mesh_dir: str | Path | None = None,
                     notes: list[str] | None = None) -> Family:
    """The family of a URDF's chain from ``base`` to ``tip``: its D-H rows scaled by ``scale`` (the ``scale``
    sampling), its joint limits, ``base`` and ``tool``, and its collision model.

    ``collision``: ``"urdf"`` keeps the chain's own ``<collision>`` shapes (:func:`chain_shapes`; they fit one
    robot, so ``scale`` must be (1, 1)); ``"capsules"`` takes capsules of ``link_radius`` around the D-H segments;
    ``None`` the first where the chain's links have shapes, ``scale`` is (1, 1) and the shapes can be read (a mesh
    found, trimesh installed), else the second. ``notes``, where given, receives a sentence for each choice the
    caller should hear of: why the capsules were taken, which moving bodies of some length have no shape (nothing is
    checked there).

    Accepted only when the family's forward kinematics, as :func:`family_yaml` writes it and
    :func:`~graphmatic_pl.kinematics.family.load_family` reads it back, matches the URDF walk within
    :data:`FK_TOLERANCE` in position and in every rotation entry on :data:`CHECK_SAMPLES` random joint vectors
    within the limits (float64).

    Raises:
        UserInputError: the file, a link or a joint is refused (:func:`read_urdf`, :meth:`UrdfModel.chain`), the
            scale range is not ``0 < lo <= hi``, or the FK does not match (naming the first joint that differs).
    """
    lo, hi = scale
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise UserInputError(f"--scale {lo:g} {hi:g}: expected factors 0 < lo <= hi (a scaled range never crosses 0)")
    if collision is not None and collision not in COLLISION_MODELS:
        raise UserInputError(f"--collision '{collision}': expected one of {', '.join(COLLISION_MODELS)}")
    model = read_urdf(path)
    chain = model.chain(base, tip)
    table, base_matrix, tool_matrix = dh_from_chain(chain)
    bodies = chain_bodies(model, chain)
    shaped = {bodies[link][0] for link, _, _ in model.collision_elements if link in bodies}
    # moving bodies without a shape, of those the D-H model gives a capsule (a row of some length: the link between
    # two joints that meet, as a spherical wrist's, has none in either model)
    bare = [k for k in range(1, chain.dof + 1) if k not in shaped and (table.a[k - 1] or table.d[k - 1])]
    notes = [] if notes is None else notes
    if collision == "urdf" and not shaped:
        raise UserInputError(f"{model.source}: --collision urdf, and no link from '{base}' to '{tip}' has a "
                             "<collision> element; expected some, or --collision capsules")
    if collision == "urdf" and (lo, hi) != (1.0, 1.0):
        raise UserInputError(f"--collision urdf with --scale {lo:g} {hi:g}: the URDF's shapes fit the robot itself, "
                             "and --scale varies its links; expected --scale 1 1, or --collision capsules")
    asked = collision
    if collision is None:
        collision = "urdf" if shaped and (lo, hi) == (1.0, 1.0) else "capsules"
        if shaped and (lo, hi) != (1.0, 1.0):
            notes.append("the URDF's own shapes fit the robot itself, which --scale varies; --scale 1 1 keeps them")
    if collision == "urdf" and bare:
        notes.append(f"{_bodies(chain, bare)} {'has' if len(bare) == 1 else 'have'} no shape: no collision is checked "
                     "there; --collision capsules puts capsules around every link instead")
    limits = chain.limits()
    joints = tuple(JointSpec(theta_range=limit, theta_off=float(off), a=(float(a), float(a)),
                             d=(float(d), float(d)), alpha=float(al), length="ad", scale=(float(lo), float(hi)),
                             name=joint.name, effort=joint.effort if joint.effort else None,
                             velocity=joint.velocity if joint.velocity else None,
                             joint_type="continuous" if _one_turn(joint) else joint.type)
                   for limit, off, a, d, al, joint in zip(limits, table.theta_off, table.a, table.d, table.alpha,
                                                          chain.moving))
    identity = np.eye(4)
    name = name or re.sub(r"[\s/\\]+", "_", model.name).strip("_") or Path(path).stem
    family = Family(name=name, joints=joints, link_radius=link_radius,
                    length_sampling="scale",
                    base=None if np.allclose(base_matrix, identity, rtol=0, atol=1e-15) else xyz_rpy(base_matrix),
                    tool=None if np.allclose(tool_matrix, identity, rtol=0, atol=1e-15) else xyz_rpy(tool_matrix))
    family = Family.from_dict(_yaml_load(family_yaml(family, source=str(path))), source=str(path))
    nominal = family.nominal_table()
    gen = torch.Generator().manual_seed(seed)
    low = torch.tensor([j.theta_range[0] for j in family.joints], dtype=torch.float64)
    width = torch.tensor([j.theta_range[1] - j.theta_range[0] for j in family.joints], dtype=torch.float64)
    q = low + width * torch.rand(CHECK_SAMPLES, family.dof, generator=gen, dtype=torch.float64)
    wrong = _mismatch(family, nominal, chain, q)
    if wrong is not None:
        raise UserInputError(f"{model.source}: the D-H family's forward kinematics differs from the URDF's at {wrong} "
                             f"by more than {FK_TOLERANCE:g} m / rad; the chain cannot be written as D-H rows"
                             + _near_parallel_hint(chain))
    frames = family.base_matrix() @ dh_frames(torch.zeros(1, family.dof, dtype=torch.float64), nominal)[0].numpy()
    # the robot's masses and visuals, for to-urdf: of the robot itself only, and optional (the chain and its shapes
    # stand without them)
    for what, key, links, read in (
            ("masses", "inertias", [link for link, _ in model.inertial_elements], chain_inertias),
            ("visuals", "visuals", [link for link, _, _ in model.visual_elements], chain_visuals)):
        if not any(link in bodies for link in links):
            continue
        if (lo, hi) != (1.0, 1.0):
            notes.append(f"the URDF's {what} fit the robot itself, which --scale varies: they are not kept")
            continue
        try:
            family = replace(family, **{key: read(model, chain, frames)})
        except UserInputError as err:
            notes.append(f"the URDF's {what} are not kept ({err})")
    if collision == "urdf":
        try:
            shapes = chain_shapes(model, chain, frames, Path(mesh_dir) if mesh_dir is not None else None)
        except _UnreadableMesh as err:
            if asked == "urdf":
                raise UserInputError(str(err)) from None
            notes.append(f"the URDF's shapes were not read ({err}), so the capsules cover every link")
            shapes = ()
        family = replace(family, shapes=shapes)
    if family.shapes or family.inertias or family.visuals:  # the file as family_yaml writes it is the family
        family = Family.from_dict(_yaml_load(family_yaml(family, source=str(path))), source=str(path))
    return family


class _UnreadableMesh(UserInputError):
    """A mesh that is not found or not read (or trimesh missing): refused where the shapes were asked for, else
    the reason the capsules were taken."""


def _bodies(chain: UrdfChain, bodies: list[int]) -> str:
    """Moving bodies by their joints: "the links of joints 'wrist_2_joint' (5) and 'wrist_3_joint' (6)"."""
    named = [f"'{chain.moving[k - 1].name}' ({k})" for k in bodies]
    return (f"the link of joint {named[0]}" if len(named) == 1
            else f"the links of joints {', '.join(named[:-1])} and {named[-1]}")


def _near_parallel_hint(chain: UrdfChain) -> str:
    """Names consecutive axes that are parallel but for a hair (a rounded pi in the URDF), the usual cause of a
    mismatch: their common normal lies kilometres away, and the parallel construction leaves the tilt out."""
    frames, _ = chain.frames(torch.zeros(1, chain.dof, dtype=torch.float64))
    axes = [f[0, :3, :3].numpy() @ np.array(j.axis) for f, j in zip(frames, chain.moving)]
    for k in range(1, len(axes)):
        sine = float(np.linalg.norm(np.cross(axes[k - 1], axes[k])))
        if 0 < sine <= _PARALLEL:
            return (f" (joints '{chain.moving[k - 1].name}' and '{chain.moving[k].name}' are nearly parallel: "
                    f"{sine:.2g} rad apart, a rounded angle in the URDF? Write it to full precision, "
                    "3.141592653589793 for pi)")
    return ""


def _yaml_load(text: str):
    import yaml

    return yaml.safe_load(text)


def _number(value: float, step: float | None = 1e-12) -> str:
    """``value`` rounded to a multiple of ``step`` (the extraction's round-off: 0.39225000000000004 is 0.39225; None:
    to 15 significant digits only, for a mass of any size), as the shortest text that reads back as that float64,
    without a trailing ``.0``. The FK check runs on the file as written, so the rounding is part of what it
    accepts."""
    text = repr(float(value) if step is None else round(float(value) / step) * step)
    text = repr(float(f"{float(text):.15g}"))
    text = "0" if text in ("0.0", "-0.0") else text
    if "e" in text:  # YAML 1.1 reads a float only with a dot in the mantissa: 5e-05 would be a string
        mantissa, exponent = text.split("e")
        return f"{mantissa if '.' in mantissa else mantissa + '.0'}e{exponent}"
    return text[:-2] if text.endswith(".0") else text


def family_yaml(family: Family, source: str | None = None) -> str:
    """A ``scale``-sampling family as a family file (metres, degrees, every number exact to float64)."""
    deg = 180.0 / math.pi

    def row(values, step: float = 1e-12) -> str:
        return "[" + ", ".join(_number(v, step) for v in values) + "]"

    family_scale = family.joints[0].scale or (1.0, 1.0)
    lines = []
    if source:
        lines.append(f"# Made by `python -m graphmatic_pl family from-urdf` from {source}.")
    lines += ["# Standard D-H rows of the nominal robot, lengths in metres, angles in degrees; theta is the URDF's",
              "# joint value and its limits (a multi-turn joint keeps its whole range).",
              *(["# A prismatic joint's travel is the URDF's joint value in metres, added to its d."]
                if family.prismatic is not None else []),
              f"name: {json.dumps(family.name)}", "units: {length: m, angle: deg}",
              f"link_radius: {_number(family.link_radius)}",
              f"length_rule: {{sampling: scale, scale: {row(family_scale)}}}"]
    for key in ("base", "tool"):
        value = getattr(family, key)
        if value is not None:
            lines.append(f"{key}: {{xyz: {row(value[0])}, rpy: {row(np.array(value[1]) * deg, 1e-10)}}}")
    lines.append("joints:")
    for j in family.joints:
        extra = "" if j.radius is None else f", radius: {_number(j.radius)}"
        if j.scale is not None and j.scale != family_scale:
            extra += f", scale: {row(j.scale)}"
        if j.name is not None:
            extra += f", name: {json.dumps(j.name)}"
        if j.joint_type is not None:
            extra += f", type: {j.joint_type}"
        for key in ("effort", "velocity"):
            if getattr(j, key) is not None:
                extra += f", {key}: {_number(getattr(j, key))}"
        limits = (f"travel: {row(j.theta_range)}" if j.prismatic  # metres: a slide's range is a length
                  else f"theta: {row(np.array(j.theta_range) * deg, 1e-10)}")
        lines.append(f"  - {{{limits}, "
                     f"theta_off: {_number(j.theta_off * deg, 1e-10)}, a: {_number(j.a[0])}, d: {_number(j.d[0])}, "
                     f"alpha: {_number(j.alpha * deg, 1e-10)}{extra}}}")
    if family.shapes:
        lines.append("# The robot's own collision shapes, each on a body (0: the base, i: the link joint i moves),")
        lines.append("# posed in that body's D-H frame; a mesh is the capsule containing its vertices (source: the")
        lines.append("# mesh).")
        lines.append("collision:")
    def placed(item) -> str:
        """A shape's or a visual's line: body, kind, sizes (a mesh's file and scale), pose, where it came from."""
        xyz, rpy = xyz_rpy(item.matrix())
        if item.kind == "mesh":
            size = f"file: {json.dumps(item.file)}, scale: {row(item.scale)}"
        elif item.kind == "box":
            size = f"size: {row(item.size)}"
        else:
            size = f"radius: {_number(item.radius)}" + ("" if item.kind == "sphere" else
                                                        f", length: {_number(item.length)}")
        source = "" if getattr(item, "source", None) is None else f", source: {json.dumps(item.source)}"
        return (f"  - {{body: {item.body}, shape: {item.kind}, {size}, xyz: {row(xyz)}, "
                f"rpy: {row(np.array(rpy) * deg, 1e-10)}{source}}}")

    lines += [placed(shape) for shape in family.shapes]
    if family.visuals:
        lines.append("# The robot's visuals (what to-urdf writes back for RViz and MoveIt), posed as the collision")
        lines.append("# shapes; a mesh by its file name as the URDF wrote it.")
        lines.append("visual:")
    lines += [placed(visual) for visual in family.visuals]
    if family.inertias:
        lines.append("# The robot's masses, per body, in its D-H frame: kg, the centre of mass in m, the inertia about")
        lines.append("# it (ixx, ixy, ixz, iyy, iyz, izz) in kg m^2.")
        lines.append("inertial:")
    for m in family.inertias:
        lines.append(f"  - {{body: {m.body}, mass: {_number(m.mass, None)}, com: {row(m.com)}, "
                     f"inertia: {row(m.inertia, 1e-15)}}}")
    return "\n".join(lines) + "\n"


def urdf_text(family: Family, table: DHTable, name: str) -> str:
    """A mesh-free URDF of one configuration (``table``) of ``family``; see the module docstring."""
    robot = ET.Element("robot", name=name)
    radii = family.link_radii

    def origin(parent: ET.Element, matrix: np.ndarray) -> None:
        xyz, rpy = xyz_rpy(matrix)
        ET.SubElement(parent, "origin", xyz=" ".join(map(repr, xyz)), rpy=" ".join(map(repr, rpy)))

    def draw(link: ET.Element, where: np.ndarray, geometry: str, tags: tuple[str, ...] | None = None,
             **size: float | str) -> None:
        """A ``<collision>`` and the same ``<visual>`` (what RViz and MoveIt draw) on ``link``; only the
        collision where the family keeps the robot's own visuals (``tags``: which to write)."""
        for tag in tags or (("collision",) if family.visuals else ("collision", "visual")):
            part = ET.SubElement(link, tag)
            origin(part, where)
            ET.SubElement(ET.SubElement(part, "geometry"), geometry,
                          **{k: v if isinstance(v, str) else repr(float(v)) for k, v in size.items()})

    def capsule(link: ET.Element, start: np.ndarray, end: np.ndarray, radius: float,
                centre: np.ndarray | None = None) -> None:
        """A capsule as URDF can write it: a cylinder (posed by ``centre``, else turned onto the segment) and a
        sphere at each end."""
        length = float(np.linalg.norm(end - start))
        if centre is None:
            axis = (end - start) / length
            # a cylinder along z turned onto the segment: rotation about y (pitch) then z (yaw)
            pitch, yaw = math.acos(max(-1.0, min(1.0, axis[2]))), math.atan2(axis[1], axis[0])
            centre = transform_matrix((start + end) / 2, (0.0, pitch, yaw))
        draw(link, centre, "cylinder", radius=radius, length=length)
        for point in (start, end):
            draw(link, transform_matrix(point, (0, 0, 0)), "sphere", radius=radius)

    def masses(link: ET.Element, body: int, to_link: np.ndarray) -> None:
        """The body's ``<inertial>``: its centre of mass and inertia moved into the link's frame."""
        for inertia in (m for m in family.inertias if m.body == body):
            com, matrix = inertia.moved(to_link)
            element = ET.SubElement(link, "inertial")
            ET.SubElement(element, "origin", xyz=" ".join(map(repr, map(float, com))), rpy="0 0 0")
            ET.SubElement(element, "mass", value=repr(inertia.mass))
            ET.SubElement(element, "inertia", **dict(zip(("ixx", "ixy", "ixz", "iyy", "iyz", "izz"),
                                                         map(repr, inertia_entries(matrix)))))

    def element_of(item) -> tuple[str, dict]:
        """A shape's or visual's URDF geometry element and its attributes (a mesh by its file name)."""
        if item.kind == "mesh":
            return "mesh", {"filename": item.file, "scale": " ".join(repr(float(v)) for v in item.scale)}
        if item.kind == "box":
            return "box", {"size": " ".join(repr(float(v)) for v in item.size)}
        if item.kind == "sphere":
            return "sphere", {"radius": item.radius}
        return item.kind, {"radius": item.radius, "length": item.length}

    def looks(link: ET.Element, body: int, to_link: np.ndarray) -> None:
        """The family's own visuals on ``body``, posed in the link's frame."""
        for visual in (v for v in family.visuals if v.body == body):
            kind, attributes = element_of(visual)
            draw(link, to_link @ visual.matrix(), kind, ("visual",), **attributes)

    def shapes(link: ET.Element, body: int, to_link: np.ndarray) -> None:
        """The family's own shapes on ``body``, posed in the link's frame by ``to_link`` (link <- D-H frame), its
        visuals, and (but the base's, on a link of its own) its mass."""
        looks(link, body, to_link)
        if body:
            masses(link, body, to_link)
        for shape in (s for s in family.shapes if s.body == body):
            where = to_link @ shape.matrix()
            if shape.kind == "capsule" and shape.length > 0:  # as stock URDF tools read it
                half = np.array([0.0, 0.0, shape.length / 2, 1.0])
                start, end = (where @ (half * [1, 1, -1, 1]))[:3], (where @ half)[:3]
                capsule(link, start, end, shape.radius, centre=where)
                continue
            # a capsule of no length (a round mesh's) is a sphere
            kind, attributes = element_of(shape) if shape.kind != "capsule" else ("sphere", {"radius": shape.radius})
            draw(link, where, kind, **attributes)

    shapes(ET.SubElement(robot, "link", name="base_link"), 0, family.base_matrix())
    if any(m.body == 0 for m in family.inertias):
        # the base's mass on a child of the root (KDL, behind robot_state_publisher and MoveIt, ignores a root
        # link's inertia; UR's own description does the same), fixed to it: still body 0 when read back
        holder = ET.SubElement(robot, "link", name="base_link_inertia")
        masses(holder, 0, family.base_matrix())
        fixed = ET.SubElement(robot, "joint", name="base_link-base_link_inertia", type="fixed")
        ET.SubElement(fixed, "parent", link="base_link")
        ET.SubElement(fixed, "child", link="base_link_inertia")
        origin(fixed, np.eye(4))
    parent, previous_tail = "base_link", family.base_matrix()
    for i in range(table.dof):
        joint = family.joints[i]
        link = ET.SubElement(robot, "link", name=f"link_{i + 1}")
        # link_i's frame: D-H frame i-1 turned by theta_i + theta_off_i, so it moves with the joint; in it the
        # link's segments run O_(i-1) -> (0, 0, d_i) -> (a_i, 0, d_i) = O_i.
        a, d = float(table.a[i]), float(table.d[i])
        middle = np.array([0.0, 0.0, d])
        if d != 0.0 and not family.shapes:
            capsule(link, np.zeros(3), middle, radii[i])
        if a != 0.0 and not family.shapes:
            capsule(link, middle, np.array([a, 0.0, d]), radii[i])
        joint_name = family.joints[i].name or f"joint_{i + 1}"  # the robot's own name where the family keeps it
        # continuous: a full-turn joint the URDF did not limit (the paper's families; a URDF's continuous joint);
        # revolute with its range otherwise, a URDF's revolute joint of one turn (its effort known) included
        continuous = joint.joint_type == "continuous" if joint.joint_type else joint.is_periodic
        element = ET.SubElement(robot, "joint", name=joint_name,
                                type="continuous" if continuous else "prismatic" if joint.prismatic else "revolute")
        ET.SubElement(element, "parent", link=parent)
        ET.SubElement(element, "child", link=f"link_{i + 1}")
        origin(element, previous_tail @ transform_matrix((0, 0, 0), (0, 0, float(table.theta_off[i]))))
        ET.SubElement(element, "axis", xyz="0 0 1")
        if not continuous:  # a multi-turn joint too: revolute, with its whole range
            ET.SubElement(element, "limit", lower=repr(joint.theta_range[0]), upper=repr(joint.theta_range[1]),
                          effort=repr(joint.effort) if joint.effort else _PLACEHOLDER,
                          velocity=repr(joint.velocity) if joint.velocity else _PLACEHOLDER)
        elif joint.effort or joint.velocity:  # a continuous joint's limit holds effort and velocity only
            ET.SubElement(element, "limit", effort=repr(joint.effort) if joint.effort else _PLACEHOLDER,
                          velocity=repr(joint.velocity) if joint.velocity else _PLACEHOLDER)
        ca, sa = math.cos(table.alpha[i]), math.sin(table.alpha[i])
        previous_tail = np.array([[1, 0, 0, a], [0, ca, -sa, 0], [0, sa, ca, d], [0, 0, 0, 1]], dtype=np.float64)
        shapes(link, i + 1, previous_tail)  # D-H frame i is link_i's frame times the row's tail
        parent = f"link_{i + 1}"
    ET.SubElement(robot, "link", name="tool0")
    element = ET.SubElement(robot, "joint", name="tool0_fixed", type="fixed")
    ET.SubElement(element, "parent", link=parent)
    ET.SubElement(element, "child", link="tool0")
    origin(element, previous_tail @ family.tool_matrix())
    ET.indent(robot)
    collision = ("the family's own collision shapes (a capsule as a cylinder and two spheres)" if family.shapes
                 else "each link a capsule (a cylinder and two spheres) of the family's radius")
    collision += (", and the robot's own visuals" if family.visuals else ", as collision and visual")
    inertial = ("the robot's masses where the family keeps them (a family from a URDF)" if family.inertias
                else "no inertial (the family holds no masses)")
    return ('<?xml version="1.0"?>\n<!-- Written by python -m graphmatic_pl family to-urdf: no meshes; '
            f'{inertial}; {collision}; the joint limits are the family\'s, '
            f'effort and velocity the family\'s where it keeps them (a family from a URDF), else placeholders '
            f'({_PLACEHOLDER}). -->\n'
            + ET.tostring(robot, encoding="unicode") + "\n")


def write_urdf(family: Family, table: DHTable, path: str | Path, name: str) -> Path:
    """Write :func:`urdf_text` to ``path`` atomically (a temporary file renamed into place)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(urdf_text(family, table, name))
    tmp.replace(path)
    return path
