"""Manipulator families: a D-H table with ranges, read from YAML, and the paper's link-length rule.

A *family* is a serial chain of revolute (or prismatic) joints described by standard D-H rows whose link lengths vary
within ranges. A *configuration* is one member of the family: every link length fixed. Everything
inside the package is in metres and radians; a family file may be written in cm / mm and degrees
(the bundled ``dof3``, ``dof5`` and ``dof6`` are the paper's Tables III-V, in cm and degrees).

Family file layout (YAML)::

    name: dof3
    units: {length: cm, angle: deg}     # optional, default {length: m, angle: rad}
    link_radius: 2.0                    # collision capsule radius (default 2 cm)
    length_rule: {sampling: rule, ratio: [0.6, 0.9], min: 5.0}   # optional, the paper's rule (min in
                                                                  # `length` units), see LENGTH_SAMPLINGS
    joints:                             # one standard D-H row per revolute joint
      - {theta: [0, 360], theta_off: 0, a: 0, d: [40, 60], alpha: 90, length: d}

Each of ``a`` and ``d`` is a number or ``[min, max]``; ``length`` names which of them is the joint's
link length U_i (the other one must be a single number).

Real robots (``docs/robots.md``) add, all optional, so that the paper's files and their digests are unchanged:

    convention: modified                # Craig's modified D-H (row i: alpha_(i-1), a_(i-1), d_i, theta_i);
                                        # default standard. Converted on load to standard rows and a base.
    base: {xyz: [0, 0, 0], rpy: [0, 0, 0]}   # fixed transforms D-H cannot express: robot base -> D-H frame 0,
    tool: {xyz: [0, 0, 10.7], rpy: [0, 0, 0]}  # and D-H frame n -> tool (lengths and angles in ``units``)
    collision:                          # the robot's own collision shapes (a URDF's), each on a body (0: the
                                        # base, i: the link joint i moves), posed in that body's D-H frame
                                        # (graphmatic_pl.kinematics.shapes)
      - {body: 2, shape: cylinder, radius: 6, length: 42, xyz: [-21, 0, 13], rpy: [0, 90, 0]}
    inertial:                           # the robot's masses (a URDF's), per body, in its D-H frame: kg, the centre
      - {body: 2, mass: 8.058, com: [-21, 0, 13], inertia: [1000, 0, 0, 1000, 0, 300]}  # of mass in `length`,
                                        # ixx ixy ixz iyy iyz izz in kg length^2 (graphmatic_pl.kinematics.inertia)
    length_rule: {sampling: scale, scale: [0.8, 1.2]}   # lengths relative to the nominal robot
    joints:
      - {theta: [-166, 166], theta_off: 0, a: -42.5, d: 0, alpha: 0, scale: [0.9, 1.1], radius: 4}
      - {type: prismatic, travel: [0, 40], theta_off: 0, a: 0, d: 10, alpha: 0}   # a slide (SCARA's z, a rail)

A ``prismatic`` row slides along its z axis: its variable q (a length, in ``travel``'s range, in ``units``) is added
to its ``d``, and its angle stays ``theta_off`` (A_i = Rz(theta_off) Tz(d + q) Tx(a) Rx(alpha)); it takes ``travel``
in place of ``theta``. Everywhere the package speaks of joint angles ``theta_i``, a prismatic joint's entry is q_i,
metres (``docs/robots.md``).

Under the ``scale`` sampling the rows' ``a`` and ``d`` are the nominal robot's, signed, and ``length`` is not
used: each configuration draws one factor per row, uniform in the row's ``scale`` (or the family's), and
multiplies that row's ``a`` and ``d`` by it, so a sign is kept, a range never crosses 0 (factors are > 0) and zero
entries stay fixed; ``scale: 1`` keeps a row fixed. The graph's link length of such a row is
``U_i = sqrt(a_i^2 + d_i^2)``, the distance the row moves the next joint's origin (for every row of the paper's
families, where one of ``a``, ``d`` is 0, this is the same number as its ``length``). ``theta`` is the joint's
limits (a range of exactly one turn wraps around; a wider one, up to :data:`MAX_TURNS` turns, is the robot's
multi-turn range, kept as it is), ``radius`` the row's collision capsule radius (default ``link_radius``), ``name``
the robot's own name of
joint (a URDF's; ``solve`` writes its angles under it too, ``to-urdf`` names the joint by it), ``effort`` (N m) and
``velocity`` (rad/s) its limits (a URDF's, written back by ``to-urdf``). ``collision`` replaces the capsules around
the D-H segments by the robot's own shapes (box, cylinder, sphere, capsule; a key ``source`` may say where one came
from): they fit one robot, so a family with them has fixed lengths (``scale: 1``).

The paper's link-length rule, U_(i+1) = max(0.75 U_i +- 0.15 U_i, 5 cm), contradicts its own tables
(it gives U_2 in [24, 54] cm where Table III says 24-36), so ``length_rule.sampling`` names how it is
read (:data:`LENGTH_SAMPLINGS`; ``docs/data.md`` measures the three readings and explains the default).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics.inertia import BodyInertia, inertia_matrix
from graphmatic_pl.kinematics.shapes import SHAPE_KINDS, VISUAL_KINDS, Shape, Visual

__all__ = ["JointSpec", "Family", "Shape",
           "DHTable", "dh_fields", "load_family", "bundled_families", "LENGTH_SAMPLINGS",
           "CONVENTIONS", "transform_matrix", "xyz_rpy"]

_LENGTH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
_ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
_JOINT_KEYS = {"theta", "theta_off", "a", "d", "alpha", "length"}
_OPTIONAL_JOINT_KEYS = {"scale", "radius", "name", "effort", "velocity", "type"}
#: The joint types a row may name (``type``); ``prismatic`` rows give ``travel`` in place of ``theta``.
JOINT_TYPES = ("revolute", "continuous", "prismatic")
#: Joint keys that describe the robot but change no sample (left out of digests).
_DESCRIPTIVE_JOINT_KEYS = ("name", "effort", "velocity", "type")
#: Names a joint may not take: the columns ``solve`` writes or reads beside the joints' own.
RESERVED_NAMES = frozenset({"target", "solution", "pos_err_mm", "rot_err_rad", "converged", "iterations", "x", "y",
                            "z", "roll", "pitch", "yaw", "qw", "qx", "qy", "qz"})
#: The widest joint range a family takes, in full turns (a UR's +-360 degrees is 2; an IRB 120's J6 +-400, 2.2):
#: a range of exactly one turn is periodic (wraps), any other, multi-turn ones included, is an interval.
MAX_TURNS = 4
_TOP_KEYS = {"name", "units", "link_radius", "length_rule", "joints", "convention", "base", "tool", "collision",
             "inertial", "visual"}
CONVENTIONS = ("standard", "modified")
#: Readings of the link-length rule, by name:
#:
#: * ``rule``: the rule as written: U_1 uniform in its range, U_(i+1) = max(U_i u, min) with u uniform in
#:   ``ratio``; the table ranges of U_2..U_n are not applied (the default);
#: * ``clipped``: the same rule, clipped to each joint's table range (the package's first reading: it puts
#:   most links at their table maximum);
#: * ``uniform``: every link length uniform in its table range, independently (no rule);
#: * ``scale``: a real robot's rows scaled by a factor per row, uniform in the row's ``scale`` range (see the
#:   module docstring); the rows' ``a`` and ``d`` are the nominal robot's.
#:
#: In every reading a link length with a single value in the table stays fixed (d_6 = 5 cm).
LENGTH_SAMPLINGS = ("rule", "clipped", "uniform", "scale")
DEFAULT_LENGTH_SAMPLING = "rule"
#: The reading of datasets made before ``length_rule.sampling`` existed (see :meth:`Family.content`).
_LEGACY_LENGTH_SAMPLING = "clipped"
#: Default collision capsule radius, in metres (see docs/data.md).
DEFAULT_LINK_RADIUS = 0.02
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class JointSpec:
    """One standard D-H row of a family, in metres and radians.

    ``a`` and ``d`` are ``(min, max)`` ranges; ``min == max`` means the value is fixed.
    ``length`` names the parameter that is the joint's link length U_i; ``"ad"`` (rows of the ``scale``
    sampling) means ``U_i = hypot(a_i, d_i)`` with ``a`` and ``d`` the nominal values, scaled together by a
    factor in ``scale``. ``radius`` is the row's collision capsule radius (``None``: the family's).
    """

    theta_range: tuple[float, float]
    theta_off: float
    a: tuple[float, float]
    d: tuple[float, float]
    alpha: float
    length: Literal["a", "d", "ad"]
    scale: tuple[float, float] | None = None
    radius: float | None = None
    #: The robot's own name of the joint (a URDF's, such as ``shoulder_pan_joint``); ``None``: ``theta_i``.
    name: str | None = None
    #: The joint's effort (N m) and velocity (rad/s) limits, where known (a URDF's ``<limit>``); ``to-urdf`` writes
    #: them back.
    effort: float | None = None
    velocity: float | None = None
    #: The URDF joint type it came from (``"revolute"``, ``"continuous"`` or ``"prismatic"``), which ``to-urdf``
    #: writes back; ``None``: continuous for a full turn, else revolute. A prismatic joint's variable is a length
    #: added to ``d`` (its ``theta_range`` the travel, metres), its angle fixed at ``theta_off``.
    joint_type: str | None = None

    @property
    def prismatic(self) -> bool:
        """Whether the joint slides (its variable ``q`` is added to ``d``, metres) rather than turns."""
        return self.joint_type == "prismatic"

    @property
    def nominal_length(self) -> float:
        """``hypot(a, d)`` of the nominal row (``"ad"`` rows)."""
        return math.hypot(self.a[0], self.d[0])

    @property
    def length_range(self) -> tuple[float, float]:
        if self.length == "ad":
            lo, hi = self.scale or (1.0, 1.0)
            return self.nominal_length * lo, self.nominal_length * hi
        return self.a if self.length == "a" else self.d

    @property
    def is_periodic(self) -> bool:
        """Whether the joint turns a full circle, so that its angle wraps around."""
        lo, hi = self.theta_range
        # 1e-6 rad: a file in radians with 6.283185 means a full turn.
        return not self.prismatic and abs((hi - lo) - _TWO_PI) < 1e-6


@dataclass(frozen=True)
class DHTable:
    """The D-H rows of one configuration: arrays of shape (n,), metres and radians.

    ``prismatic`` (n,) bool marks the sliding joints, whose variable ``q_i`` is added to ``d_i`` (metres) while
    their angle stays ``theta_off_i``; ``None`` (every joint revolute, the paper's) or all False mean the same.
    """

    a: np.ndarray
    d: np.ndarray
    alpha: np.ndarray
    theta_off: np.ndarray
    prismatic: np.ndarray | None = None

    def __post_init__(self) -> None:
        # Own float64 copies: a table built from a pandas or Arrow column (read-only memory) would otherwise make
        # every torch.as_tensor of it warn, and a caller's later edit of its array would change this table.
        for name in DH_FIELDS:
            object.__setattr__(self, name, np.array(getattr(self, name), dtype=np.float64).reshape(-1))
        if len({len(getattr(self, name)) for name in DH_FIELDS}) != 1:
            raise ValueError("DHTable: a, d, alpha and theta_off must have one entry per joint each, got lengths "
                             + ", ".join(str(len(getattr(self, name))) for name in DH_FIELDS))
        if self.prismatic is not None:
            kinds = np.array(self.prismatic, dtype=bool).reshape(-1)
            if kinds.shape != self.a.shape:
                raise ValueError(f"DHTable: prismatic of {kinds.size} joints for {self.a.size}: expected one flag "
                                 "per joint")
            object.__setattr__(self, "prismatic", kinds if kinds.any() else None)

    @property
    def dof(self) -> int:
        return len(self.a)

    @cached_property
    def kernel_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``a, d, alpha, theta_off`` as (1, n) views, as the compiled kernels take one arm: made once per table (a
        single target's refinement costs a few microseconds, and these views one of them)."""
        return tuple(getattr(self, name).reshape(1, -1) for name in DH_FIELDS)


#: The D-H fields of a joint row, in the order of :class:`DHTable`: the one list the package reads them by
#: (dataset columns ``a_i, d_i, alpha_i, theta_off_i``, manifests, chain tables, predictions).
DH_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(DHTable) if f.name != "prismatic")


@dataclass(frozen=True)
class Family:
    """A family of serial manipulators: D-H rows with link-length ranges and the link-length rule."""

    name: str
    joints: tuple[JointSpec, ...]
    link_radius: float = DEFAULT_LINK_RADIUS
    length_ratio: tuple[float, float] = (0.6, 0.9)
    min_length: float = 0.05
    length_sampling: str = DEFAULT_LENGTH_SAMPLING
    #: Fixed transforms robot base -> D-H frame 0 and D-H frame n -> tool, each ``(xyz, rpy)`` in metres and
    #: radians (``R = Rz(yaw) Ry(pitch) Rx(roll)``, URDF's), or ``None`` for the identity.
    base: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    tool: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    #: The robot's own collision shapes (:mod:`graphmatic_pl.kinematics.shapes`); empty: capsules of the links'
    #: radii around the D-H segments.
    shapes: tuple[Shape, ...] = ()
    #: The robot's masses, one per body that has any (:mod:`graphmatic_pl.kinematics.inertia`); ``to-urdf`` writes
    #: them back.
    inertias: tuple[BodyInertia, ...] = ()
    #: The robot's ``<visual>`` elements (:class:`~graphmatic_pl.kinematics.shapes.Visual`), for ``to-urdf``.
    visuals: tuple[Visual, ...] = ()

    def __post_init__(self) -> None:
        if self.length_sampling not in LENGTH_SAMPLINGS:
            raise UserInputError(f"family '{self.name}': length_rule.sampling '{self.length_sampling}': expected "
                                 f"one of {', '.join(LENGTH_SAMPLINGS)}")
        nominal = {j.length == "ad" for j in self.joints}
        if nominal == {True} and self.length_sampling != "scale":
            raise UserInputError(f"family '{self.name}': length_rule.sampling '{self.length_sampling}': its rows are a "
                                 "nominal robot's (no 'length' key), which only the 'scale' sampling reads")
        if nominal != {True} and self.length_sampling == "scale":
            raise UserInputError(f"family '{self.name}': length_rule.sampling 'scale': its rows name their link "
                                 "length ('length' key), which only rule, clipped and uniform read")
        varies = any(j.length_range[0] != j.length_range[1] for j in self.joints)
        for key, what, held, otherwise in (
                ("collision", "own shapes", self.shapes, " (capsules of link_radius around the D-H segments)"),
                ("inertial", "masses", self.inertias, ""), ("visual", "visuals", self.visuals, "")):
            if held and varies:
                raise UserInputError(f"family '{self.name}': {key}: the robot's {what} fit one robot, and its link "
                                     f"lengths vary; expected fixed lengths (scale: 1) or no {key} key{otherwise}")
        if any(not 0 <= v.body <= self.dof for v in self.visuals):
            raise UserInputError(f"family '{self.name}': visual: a body out of 0 (the base) to {self.dof}")
        bodies = [m.body for m in self.inertias]
        if len(set(bodies)) != len(bodies) or not all(0 <= b <= self.dof for b in bodies):
            raise UserInputError(f"family '{self.name}': inertial: bodies {bodies}; expected each body 0 (the base) "
                                 f"to {self.dof} once at most")
        wrong = [s.body for s in self.shapes if not 0 <= s.body <= self.dof]
        if wrong:
            raise UserInputError(f"family '{self.name}': collision: a shape on body {wrong[0]}; expected bodies 0 "
                                 f"(the base) to {self.dof}")

    @property
    def dof(self) -> int:
        return len(self.joints)

    @property
    def joint_names(self) -> tuple[str, ...] | None:
        """The joints' own names where every joint has one (a family from a URDF), else ``None``."""
        names = tuple(j.name for j in self.joints)
        return names if all(n is not None for n in names) else None

    @property
    def link_radii(self) -> tuple[float, ...]:
        """The collision capsule radius of every link, metres."""
        return tuple(self.link_radius if j.radius is None else j.radius for j in self.joints)

    def base_matrix(self) -> np.ndarray:
        """The 4x4 transform robot base -> D-H frame 0 (float64; the identity without ``base``)."""
        return transform_matrix(*self.base) if self.base else np.eye(4)

    def tool_matrix(self) -> np.ndarray:
        """The 4x4 transform D-H frame n -> tool (float64; the identity without ``tool``)."""
        return transform_matrix(*self.tool) if self.tool else np.eye(4)

    def with_length_sampling(self, sampling: str | None) -> Family:
        """This family with another reading of the link-length rule (``None``: unchanged)."""
        return self if sampling is None else replace(self, length_sampling=sampling)

    def sample_link_lengths(self, rng: np.random.Generator) -> np.ndarray:
        """Draw the link lengths U_1..U_n of one configuration (metres), by ``length_sampling``.

        ``rule``: U_1 uniform in its range; U_(i+1) = max(U_i * u, min_length) with u uniform in
        ``length_ratio``. ``clipped``: the same, clipped to joint i+1's range. ``uniform``: each U_i
        uniform in its range. ``scale``: each U_i the nominal row's ``hypot(a, d)`` times a factor uniform in
        the row's ``scale``. A length with a single value stays fixed (and draws nothing from ``rng``).
        """
        lengths = np.empty(self.dof)
        for i, joint in enumerate(self.joints):
            lo, hi = joint.length_range
            if lo == hi:
                lengths[i] = lo
            elif self.length_sampling == "scale":
                lengths[i] = joint.nominal_length * rng.uniform(*joint.scale)
            elif i == 0 or self.length_sampling == "uniform":
                lengths[i] = rng.uniform(lo, hi)
            else:
                u = max(lengths[i - 1] * rng.uniform(*self.length_ratio), self.min_length)
                lengths[i] = min(max(u, lo), hi) if self.length_sampling == "clipped" else u
        return lengths

    def nominal_table(self) -> DHTable:
        """The D-H rows of the family's nominal robot: a ``scale`` family's rows as written (its robot, for a
        family of one), every length range's middle for the paper's families."""
        return self.dh_table(np.array([j.nominal_length if j.length == "ad" else sum(j.length_range) / 2
                                       for j in self.joints]))

    def dh_table(self, lengths: np.ndarray) -> DHTable:
        """The D-H rows of the configuration with link lengths ``lengths`` (shape (n,), metres)."""
        lengths = np.asarray(lengths, dtype=np.float64)
        if lengths.shape != (self.dof,):
            raise ValueError(f"expected {self.dof} link lengths, got shape {lengths.shape}")
        # "ad" rows: the nominal a and d times U_i / hypot(a, d), the row's factor (1 for a zero row)
        factor = [u / j.nominal_length if j.length == "ad" and j.nominal_length > 0 else 1.0
                  for u, j in zip(lengths, self.joints)]
        a = np.array([u if j.length == "a" else j.a[0] * f for u, j, f in zip(lengths, self.joints, factor)])
        d = np.array([u if j.length == "d" else j.d[0] * f for u, j, f in zip(lengths, self.joints, factor)])
        alpha = np.array([j.alpha for j in self.joints])
        theta_off = np.array([j.theta_off for j in self.joints])
        return DHTable(a=a, d=d, alpha=alpha, theta_off=theta_off, prismatic=self.prismatic)

    @property
    def prismatic(self) -> np.ndarray | None:
        """(n,) bool, the sliding joints, or ``None`` where every joint turns (:class:`DHTable`'s ``prismatic``); a
        new array each call (the flags are found once)."""
        kinds = self._slides
        return None if kinds is None else np.array(kinds, dtype=bool)

    @cached_property
    def _slides(self) -> tuple[bool, ...] | None:
        kinds = tuple(j.prismatic for j in self.joints)
        return kinds if any(kinds) else None

    def to_dict(self) -> dict[str, Any]:
        """The whole family in metres and radians, standard D-H: what the manifest stores and what hashes name.

        The keys of real robots (``base``, ``tool``, a row's ``scale`` and ``radius``) appear only when set, so
        the paper's families keep the layout and digests they had before those keys existed.
        """
        out: dict[str, Any] = {
            "name": self.name,
            "units": {"length": "m", "angle": "rad"},
            "link_radius": self.link_radius,
            "length_rule": {"sampling": self.length_sampling, "ratio": list(self.length_ratio),
                            "min": self.min_length},
            "joints": [],
        }
        for j in self.joints:
            row: dict[str, Any] = {"travel" if j.prismatic else "theta": list(j.theta_range), "theta_off": j.theta_off}
            if j.length == "ad":
                row.update(a=j.a[0], d=j.d[0], alpha=j.alpha, scale=list(j.scale))
            else:
                row.update(a=list(j.a), d=list(j.d), alpha=j.alpha, length=j.length)
            if j.radius is not None:
                row["radius"] = j.radius
            for key in ("name", "effort", "velocity"):
                if getattr(j, key) is not None:
                    row[key] = getattr(j, key)
            if j.joint_type is not None:
                row["type"] = j.joint_type
            out["joints"].append(row)
        for key in ("base", "tool"):
            if getattr(self, key) is not None:
                xyz, rpy = getattr(self, key)
                out[key] = {"xyz": list(xyz), "rpy": list(rpy)}
        if self.shapes:
            out["collision"] = [_placed_dict(shape) for shape in self.shapes]
        if self.inertias:
            out["inertial"] = [{"body": m.body, "mass": m.mass, "com": list(m.com), "inertia": list(m.inertia)}
                               for m in self.inertias]
        if self.visuals:
            out["visual"] = [_placed_dict(v) for v in self.visuals]
        return out

    def content(self) -> dict[str, Any]:
        """What digests hash: :meth:`to_dict`, without the sampling of the legacy reading and without the joints'
        names, types, effort and velocity (they change no sample).

        Datasets made before ``length_rule.sampling`` existed used the ``clipped`` reading and hashed no
        sampling key; leaving it out for that reading keeps their folder digests, so they stay valid.
        """
        out = self.to_dict()
        if self.length_sampling == _LEGACY_LENGTH_SAMPLING:
            del out["length_rule"]["sampling"]
        # what names and drives a joint does not change the samples: renaming a joint keeps the datasets
        for row in out["joints"]:
            for key in _DESCRIPTIVE_JOINT_KEYS:
                if not (key == "type" and row.get(key) == "prismatic"):  # a slide changes every sample
                    row.pop(key, None)
        for shape in out.get("collision", ()):
            shape.pop("source", None)
        out.pop("inertial", None)  # masses and looks change no sample
        out.pop("visual", None)
        return out

    def digest(self) -> str:
        """A short content hash: two families with the same table and rule have the same digest."""
        text = json.dumps(self.content(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:8]

    @classmethod
    def from_dict(cls, raw: Any, source: str = "<dict>") -> Family:
        """Build a family from the parsed YAML layout of the module docstring, validating every key."""
        return _parse_family(raw, source)


def dh_fields(dh: DHTable | Mapping[str, Any]) -> dict[str, Any]:
    """The D-H fields ``a, d, alpha, theta_off`` of a :class:`DHTable` or a mapping, as they are.

    Raises:
        ValueError: neither, or a mapping without one of the four keys.
    """
    if isinstance(dh, DHTable):
        return {k: getattr(dh, k) for k in DH_FIELDS}
    if isinstance(dh, Mapping) and set(DH_FIELDS) <= set(dh):
        return {k: dh[k] for k in DH_FIELDS}
    raise ValueError(f"dh: expected a DHTable or a mapping with keys {', '.join(DH_FIELDS)}")


def joint_kinds(dh: DHTable | Mapping[str, Any] | None) -> np.ndarray | None:
    """The sliding joints of D-H rows, (n,) bool: a :class:`DHTable`'s ``prismatic``, a mapping's ``"prismatic"``
    key; ``None`` where every joint turns (or none is given)."""
    if dh is None:
        return None
    kinds = dh.prismatic if isinstance(dh, DHTable) else (dh.get("prismatic") if isinstance(dh, Mapping) else None)
    if kinds is None:
        return None
    kinds = np.asarray(kinds.detach().cpu() if hasattr(kinds, "detach") else kinds, dtype=bool).reshape(-1)
    return kinds if kinds.any() else None


def bundled_families() -> list[str]:
    """Names of the families shipped with the package (``dof3``, ``dof5``, ``dof6``)."""
    folder = resources.files("graphmatic_pl.kinematics") / "families"
    return sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))


def load_family(name_or_path: str | Path) -> Family:
    """Load a bundled family by name (``"dof6"``) or a user's family file by path.

    Raises:
        UserInputError: the name is unknown, the file is missing, or its content is malformed.
    """
    text_name = str(name_or_path)
    if text_name in bundled_families():
        resource = resources.files("graphmatic_pl.kinematics") / "families" / f"{text_name}.yaml"
        source, text = text_name, resource.read_text()
    else:
        path = Path(text_name)
        if not (path.suffix in {".yaml", ".yml"} or path.exists()):
            raise UserInputError(
                f"unknown family '{text_name}': expected one of {', '.join(bundled_families())} "
                "or the path of a family YAML file"
            )
        if not path.is_file():
            raise UserInputError(f"family file '{text_name}' does not exist")
        try:
            source, text = text_name, path.read_text()
        except (OSError, UnicodeDecodeError) as err:
            raise UserInputError(f"family file '{text_name}' is not a readable text file ({err})") from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        raise UserInputError(f"family file '{source}' is not valid YAML{where}") from None
    return _parse_family(raw, source)


def transform_matrix(xyz, rpy) -> np.ndarray:
    """The 4x4 float64 transform of a translation and roll-pitch-yaw, ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (URDF)."""
    (cr, cp, cy), (sr, sp, sy) = np.cos(rpy), np.sin(rpy)
    out = np.eye(4)
    out[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                   [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                   [-sp, cp * sr, cp * cr]]
    out[:3, 3] = xyz
    return out


def xyz_rpy(matrix: np.ndarray) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Inverse of :func:`transform_matrix`: ``(xyz, rpy)`` of a 4x4 transform, pitch in [-pi/2, pi/2].

    Yaw first, then pitch and roll from the matrix turned back by it: accurate to round-off at every distance from
    the gimbal lock (pitch = +-pi/2, where only roll - yaw or roll + yaw is defined and yaw comes out 0), where
    ``roll = atan2(R21, R22)`` would lose digits as 1 / cos(pitch).
    """
    m = np.asarray(matrix, dtype=np.float64)
    rot = m[:3, :3]
    yaw = math.atan2(rot[1, 0], rot[0, 0])
    cy, sy = math.cos(yaw), math.sin(yaw)
    pitch = math.atan2(-rot[2, 0], cy * rot[0, 0] + sy * rot[1, 0])
    roll = math.atan2(sy * rot[0, 2] - cy * rot[1, 2], cy * rot[1, 1] - sy * rot[0, 1])
    return tuple(float(v) for v in m[:3, 3]), (roll, pitch, yaw)


def _placed_dict(item: Shape | Visual) -> dict[str, Any]:
    """A shape or a visual as :meth:`Family.to_dict` stores it: metres, radians, the pose as xyz and rpy."""
    xyz, rpy = xyz_rpy(item.matrix())
    out: dict[str, Any] = {"body": item.body, "shape": item.kind}
    if item.kind == "mesh":
        out.update(file=item.file, scale=list(item.scale))
    elif item.kind == "box":
        out["size"] = list(item.size)
    else:
        out["radius"] = item.radius
        if item.kind != "sphere":
            out["length"] = item.length
    out.update(xyz=list(xyz), rpy=list(rpy))
    if getattr(item, "source", None) is not None:
        out["source"] = item.source
    return out


def _rx_tx(alpha: float, a: float) -> np.ndarray:
    """R_x(alpha) T_x(a) (= T_x(a) R_x(alpha)): the head of a modified D-H row."""
    out = np.eye(4)
    ca, sa = math.cos(alpha), math.sin(alpha)
    out[1:3, 1:3] = [[ca, -sa], [sa, ca]]
    out[0, 3] = a
    return out


def _parse_family(raw: Any, source: str) -> Family:
    def fail(where: str, expected: str, got: Any) -> UserInputError:
        return UserInputError(f"family '{source}': {where}: expected {expected}, got {got!r}")

    if not isinstance(raw, dict):
        raise fail("top level", "a mapping with keys name, joints, ...", raw)
    unknown = set(raw) - _TOP_KEYS
    if unknown:
        raise fail("top level", f"only the keys {sorted(_TOP_KEYS)}", sorted(unknown))
    units = raw.get("units") or {}
    if not isinstance(units, dict) or set(units) - {"length", "angle"}:
        raise fail("units", "a mapping {length: m|cm|mm, angle: rad|deg}", units)
    length_unit, angle_unit = units.get("length", "m"), units.get("angle", "rad")
    if length_unit not in _LENGTH_UNITS:
        raise fail("units.length", "one of m, cm, mm", length_unit)
    if angle_unit not in _ANGLE_UNITS:
        raise fail("units.angle", "one of rad, deg", angle_unit)
    to_m, to_rad = _LENGTH_UNITS[length_unit], _ANGLE_UNITS[angle_unit]

    def number(value: Any, where: str) -> float:
        if isinstance(value, str):  # YAML 1.1 reads 5e-05 (no dot in the mantissa) as a string
            try:
                value = float(value)
            except ValueError:
                raise fail(where, "a finite number", value) from None
        try:
            ok = not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)
        except OverflowError:  # an integer of hundreds of digits
            ok = False
        if not ok:
            raise fail(where, "a finite number", value)
        return float(value)

    def value_range(value: Any, where: str) -> tuple[float, float]:
        if isinstance(value, list):
            if len(value) != 2:
                raise fail(where, "a number or [min, max]", value)
            lo, hi = number(value[0], where), number(value[1], where)
            if lo > hi:
                raise fail(where, "[min, max] with min <= max", value)
            return lo, hi
        v = number(value, where)
        return v, v

    def scale_range(value: Any, where: str) -> tuple[float, float]:
        lo, hi = value_range(value, where)
        if lo <= 0:
            raise fail(where, "factors [lo, hi] with 0 < lo <= hi (a scaled range never crosses 0)", value)
        return lo, hi

    def frame(key: str) -> tuple[tuple[float, float, float], tuple[float, float, float]] | None:
        value = raw.get(key)
        if value is None:
            return None
        if not isinstance(value, dict) or set(value) - {"xyz", "rpy"}:
            raise fail(key, "a mapping {xyz: [x, y, z], rpy: [roll, pitch, yaw]}", value)
        parts = []
        for part, unit in (("xyz", to_m), ("rpy", to_rad)):
            given = value.get(part, [0, 0, 0])
            if not isinstance(given, list) or len(given) != 3:
                raise fail(f"{key}.{part}", "a list of 3 numbers", given)
            parts.append(tuple(number(v, f"{key}.{part}") * unit for v in given))
        return parts[0], parts[1]

    name = raw.get("name", Path(source).stem)
    if not isinstance(name, str) or not name or any(c in name for c in "/\\ "):
        raise fail("name", "a non-empty name without spaces or slashes", name)
    convention = raw.get("convention", "standard")
    if convention not in CONVENTIONS:
        raise fail("convention", f"one of {', '.join(CONVENTIONS)}", convention)
    joints_raw = raw.get("joints")
    if not isinstance(joints_raw, list) or not joints_raw:
        raise fail("joints", "a non-empty list of D-H rows", joints_raw)

    rule = raw.get("length_rule") or {}
    if not isinstance(rule, dict) or set(rule) - {"sampling", "ratio", "min", "scale"}:
        raise fail("length_rule", "a mapping {sampling: rule|clipped|uniform|scale, ratio: [lo, hi], min: length, "
                   "scale: [lo, hi]}", rule)
    sampling = rule.get("sampling", DEFAULT_LENGTH_SAMPLING)
    if sampling not in LENGTH_SAMPLINGS:
        raise fail("length_rule.sampling", f"one of {', '.join(LENGTH_SAMPLINGS)}", sampling)
    scaled = sampling == "scale"
    if "scale" in rule and not scaled:
        raise fail("length_rule.scale", "no scale unless length_rule.sampling is 'scale'", rule["scale"])
    family_scale = scale_range(rule.get("scale", 1.0), "length_rule.scale")
    if convention == "modified" and not scaled:
        raise fail("length_rule.sampling", "'scale' for a modified D-H table (the paper's rule reads standard "
                   "rows)", sampling)

    required = (_JOINT_KEYS - {"length"}) if scaled else _JOINT_KEYS
    allowed = required | _OPTIONAL_JOINT_KEYS
    rows = []
    for i, row in enumerate(joints_raw):
        where = f"joints[{i}]"
        if not isinstance(row, dict):
            raise fail(where, f"a mapping with keys {', '.join(sorted(required))}", row)
        slides = row.get("type") == "prismatic"
        if slides:  # the joint variable's range is the travel, a length; theta_off its fixed angle
            if "theta" in row:
                raise fail(f"{where}.theta", "no theta for a prismatic joint (its angle is theta_off, its range "
                           "travel)", row["theta"])
            if "travel" not in row:
                raise fail(f"{where}.travel", "the prismatic joint's range [min, max], in length units", None)
            row = {("theta" if k == "travel" else k): v for k, v in row.items()}
        elif "travel" in row:
            raise fail(f"{where}.travel", "travel only on a joint of type prismatic (a revolute joint's range is "
                       "theta)", row["travel"])
        missing, extra = required - set(row), set(row) - allowed
        if scaled and "length" in row:
            raise fail(f"{where}.length", "no 'length' key under the scale sampling (every row's a and d scale "
                       "together)", row["length"])
        if missing or extra:
            raise fail(where, f"the keys {sorted(required)}, optionally {sorted(_OPTIONAL_JOINT_KEYS)}", sorted(row))
        theta = value_range(row["theta"], f"{where}.{'travel' if slides else 'theta'}")
        width = (theta[1] - theta[0]) * to_rad
        if slides and not theta[1] > theta[0]:
            raise fail(f"{where}.travel", "[min, max] with max > min", row["theta"])
        if not slides and not 0 < width <= MAX_TURNS * _TWO_PI + 1e-6:
            raise fail(f"{where}.theta", f"[min, max] with 0 < max - min <= {MAX_TURNS} full turns", row["theta"])
        a = value_range(row["a"], f"{where}.a")
        d = value_range(row["d"], f"{where}.d")
        if scaled:
            if a[0] != a[1] or d[0] != d[1]:
                raise fail(f"{where}.{'a' if a[0] != a[1] else 'd'}", "the nominal robot's single value (the "
                           "scale sampling varies it)", row["a" if a[0] != a[1] else "d"])
            length = "ad"
        else:
            if "scale" in row:
                raise fail(f"{where}.scale", "no scale unless length_rule.sampling is 'scale'", row["scale"])
            length = row["length"]
            if length not in ("a", "d"):
                raise fail(f"{where}.length", "'a' or 'd'", length)
            other = "d" if length == "a" else "a"
            other_range = d if length == "a" else a
            if other_range[0] != other_range[1]:
                raise fail(f"{where}.{other}", f"a single number (the link length of this joint is '{length}')",
                           row[other])
            u_lo = (a if length == "a" else d)[0]
            if u_lo <= 0:
                raise fail(f"{where}.{length}", "a link length > 0", row[length])
        radius = None
        if "radius" in row:
            radius = number(row["radius"], f"{where}.radius") * to_m
            if radius <= 0:
                raise fail(f"{where}.radius", "a radius > 0", row["radius"])
        joint_name = row.get("name")
        if joint_name is not None and not (isinstance(joint_name, str)
                                           and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.\-]*", joint_name)):
            raise fail(f"{where}.name", "the joint's name: letters, digits, '_', '.', '-', not starting with a digit",
                       joint_name)
        if joint_name is not None and (joint_name in RESERVED_NAMES or re.fullmatch(r"(theta|near|theta_ref)_\d+",
                                                                                     joint_name)):
            raise fail(f"{where}.name", "a name that is not one of solve's own columns "
                       f"({', '.join(sorted(RESERVED_NAMES))}, theta_i, near_i, theta_ref_i)", joint_name)
        limits_of_row = {}
        for key in ("effort", "velocity"):
            if key in row:
                value = number(row[key], f"{where}.{key}")
                if not value > 0:
                    raise fail(f"{where}.{key}", f"the joint's {key} limit > 0", row[key])
                limits_of_row[key] = value
        joint_type = row.get("type")
        if joint_type is not None and joint_type not in JOINT_TYPES:
            raise fail(f"{where}.type", f"one of {', '.join(JOINT_TYPES)} (the URDF joint type)", joint_type)
        if slides and convention == "modified":
            raise fail(f"{where}.type", "revolute joints in a modified D-H table (prismatic joints are read in "
                       "standard rows)", joint_type)
        if joint_type == "continuous" and abs(width - _TWO_PI) > 1e-6:
            raise fail(f"{where}.theta", "one full turn for a continuous joint", row["theta"])
        rows.append(dict(
            name=joint_name, joint_type=joint_type, **limits_of_row,
            theta_range=(theta[0] * to_m, theta[1] * to_m) if slides else (theta[0] * to_rad, theta[1] * to_rad),
            theta_off=number(row["theta_off"], f"{where}.theta_off") * to_rad,
            a=(a[0] * to_m, a[1] * to_m),
            d=(d[0] * to_m, d[1] * to_m),
            alpha=number(row["alpha"], f"{where}.alpha") * to_rad,
            length=length,
            scale=scale_range(row["scale"], f"{where}.scale") if "scale" in row else (family_scale if scaled
                                                                                       else None),
            radius=radius,
        ))

    base, tool = frame("base"), frame("tool")
    shapes = _parse_placed(raw.get("collision"), "collision", fail, number, to_m, to_rad, len(rows))
    inertias = _parse_inertias(raw.get("inertial"), fail, number, to_m, len(rows))
    visuals = _parse_placed(raw.get("visual"), "visual", fail, number, to_m, to_rad, len(rows))
    if visuals and convention == "modified":
        raise fail("visual", "visuals in a standard D-H family's frames (convention: standard)", "convention: modified")
    if inertias and convention == "modified":
        raise fail("inertial", "masses in a standard D-H family's frames (convention: standard; a modified table's "
                   "frames are not the standard rows it becomes)", "convention: modified")
    if shapes and convention == "modified":
        raise fail("collision", "shapes in a standard D-H family's frames (convention: standard; a modified "
                   "table's frames are not the standard rows it becomes)", "convention: modified")
    if convention == "modified":
        # Craig's row i holds alpha_(i-1), a_(i-1), d_i, theta_i. The product
        # prod_i Rx(alpha_(i-1)) Tx(a_(i-1)) Rz(theta_i) Tz(d_i) regroups into Rx(alpha_0) Tx(a_0) (a fixed base)
        # times standard rows (theta_i, d_i, a_i, alpha_i) whose a and alpha are the next modified row's, the last
        # standard row's being 0. Row i's scale scales the standard row i it becomes (d_i and a_i).
        head = _rx_tx(rows[0]["alpha"], rows[0]["a"][0])
        base_matrix = (transform_matrix(*base) if base else np.eye(4)) @ head
        base = None if np.array_equal(base_matrix, np.eye(4)) else xyz_rpy(base_matrix)
        for row, following in zip(rows, [*rows[1:], None]):
            row["a"], row["alpha"] = ((following["a"], following["alpha"]) if following else ((0.0, 0.0), 0.0))
    names = [row["name"] for row in rows if row["name"] is not None]
    if len(set(names)) != len(names):
        raise fail("joints[*].name", "a different name for every joint", names)
    joints = [JointSpec(**row) for row in rows]

    radius = number(raw.get("link_radius", DEFAULT_LINK_RADIUS / to_m), "link_radius") * to_m
    if radius <= 0:
        raise fail("link_radius", "a radius > 0", raw.get("link_radius"))
    ratio = value_range(rule.get("ratio", [0.6, 0.9]), "length_rule.ratio")
    if ratio[0] <= 0:
        raise fail("length_rule.ratio", "[lo, hi] with 0 < lo <= hi", rule.get("ratio"))
    min_length = number(rule.get("min", 0.05 / to_m), "length_rule.min") * to_m
    if min_length < 0:
        raise fail("length_rule.min", "a length >= 0", rule.get("min"))
    return Family(name=name, joints=tuple(joints), link_radius=radius, length_ratio=ratio,
                  min_length=min_length, length_sampling=sampling, base=base, tool=tool, shapes=shapes,
                  inertias=inertias, visuals=visuals)


def _parse_inertias(raw: Any, fail, number, to_m: float, dof: int) -> tuple[BodyInertia, ...]:
    """The ``inertial`` list of a family file as :class:`BodyInertia` objects (kg, metres, kg m^2)."""
    if raw is None:
        return ()
    if not isinstance(raw, list) or not raw:
        raise fail("inertial", "a non-empty list of {body, mass, com: [x, y, z], inertia: [ixx, ixy, ixz, iyy, iyz, "
                   "izz]}", raw)
    out = []
    for k, entry in enumerate(raw):
        where = f"inertial[{k}]"
        if not isinstance(entry, dict) or set(entry) != {"body", "mass", "com", "inertia"}:
            raise fail(where, "the keys body, mass, com, inertia", sorted(entry) if isinstance(entry, dict) else entry)
        body = _body(entry, where, fail, dof)
        mass = number(entry["mass"], f"{where}.mass")
        if not mass > 0:
            raise fail(f"{where}.mass", "a mass > 0 (kg)", entry["mass"])
        for key, count in (("com", 3), ("inertia", 6)):
            if not isinstance(entry[key], list) or len(entry[key]) != count:
                raise fail(f"{where}.{key}", f"a list of {count} numbers", entry[key])
        com = tuple(number(v, f"{where}.com") * to_m for v in entry["com"])
        inertia = tuple(number(v, f"{where}.inertia") * to_m * to_m for v in entry["inertia"])
        if np.linalg.eigvalsh(inertia_matrix(inertia)).min() < -1e-12 * max(1.0, max(map(abs, inertia))):
            raise fail(f"{where}.inertia", "a positive semi-definite inertia (ixx, ixy, ixz, iyy, iyz, izz)",
                       entry["inertia"])
        out.append(BodyInertia(body=body, mass=mass, com=com, inertia=inertia))
    return tuple(out)


def _body(entry: dict, where: str, fail, dof: int) -> int:
    """A shape's or visual's ``body``: 0 (the base) to ``dof``."""
    body = entry["body"]
    if isinstance(body, bool) or not isinstance(body, int) or not 0 <= body <= dof:
        raise fail(f"{where}.body", f"a body 0 (the base) to {dof} (the link joint {dof} moves)", body)
    return body


def _pose(entry: dict, where: str, fail, number, to_m: float, to_rad: float) -> tuple:
    """A shape's or visual's pose from its ``xyz`` and ``rpy`` (in the file's units; default 0), as nested tuples."""
    parts = []
    for part, unit in (("xyz", to_m), ("rpy", to_rad)):
        given = entry.get(part, [0, 0, 0])
        if not isinstance(given, list) or len(given) != 3:
            raise fail(f"{where}.{part}", "a list of 3 numbers", given)
        parts.append([number(v, f"{where}.{part}") * unit for v in given])
    return tuple(map(tuple, transform_matrix(*parts)))


def _parse_placed(raw: Any, key: str, fail, number, to_m: float, to_rad: float, dof: int) -> tuple:
    """The ``collision`` list of a family file as :class:`Shape` objects, or its ``visual`` list as :class:`Visual`
    ones (also meshes ``{body, shape: mesh, file, scale, xyz, rpy}``), in metres and radians."""
    if raw is None:
        return ()
    kinds = SHAPE_KINDS if key == "collision" else VISUAL_KINDS
    if not isinstance(raw, list) or not raw:
        raise fail(key, "a non-empty list of shapes {body, shape, size or radius [and length], xyz, rpy}"
                   if key == "collision" else "a non-empty list of visuals {body, shape, ...}", raw)
    out = []
    for k, entry in enumerate(raw):
        where = f"{key}[{k}]"
        kind = entry.get("shape") if isinstance(entry, dict) else None
        if kind not in kinds:
            raise fail(f"{where}.shape", f"one of {', '.join(kinds)}", kind if isinstance(entry, dict) else entry)
        optional = ("scale", "xyz", "rpy") if kind == "mesh" else ("xyz", "rpy", "source")
        if set(entry) - {"body", "shape", *optional, *kinds[kind]} or not {"body", *kinds[kind]} <= set(entry):
            raise fail(where, f"the keys body, shape, {', '.join(kinds[kind])}, optionally {', '.join(optional)} "
                       f"(a {kind})", sorted(entry))
        body = _body(entry, where, fail, dof)
        pose = _pose(entry, where, fail, number, to_m, to_rad)
        if kind == "mesh":
            if not isinstance(entry["file"], str) or not entry["file"]:
                raise fail(f"{where}.file", "the mesh's file name", entry["file"])
            scale = entry.get("scale", [1, 1, 1])
            if not isinstance(scale, list) or len(scale) != 3:
                raise fail(f"{where}.scale", "three factors [x, y, z]", scale)
            scale = tuple(number(v, f"{where}.scale") for v in scale)
            if 0.0 in scale:
                raise fail(f"{where}.scale", "factors other than 0", entry["scale"])
            out.append(Visual(body=body, kind="mesh", pose=pose, file=entry["file"], scale=scale))
            continue
        sizes = {}
        for size in kinds[kind]:
            values = entry[size] if size == "size" else [entry[size]]
            if not isinstance(values, list) or len(values) != (3 if size == "size" else 1):
                raise fail(f"{where}.{size}", "three edge lengths [x, y, z]" if size == "size" else "a number",
                           entry[size])
            values = [number(v, f"{where}.{size}") * to_m for v in values]
            if not all(v > 0 for v in values) and not (size == "length" and kind == "capsule" and values[0] == 0):
                raise fail(f"{where}.{size}", "sizes > 0", entry[size])
            sizes[size] = tuple(values) if size == "size" else values[0]
        source = entry.get("source")
        if source is not None and not isinstance(source, str):
            raise fail(f"{where}.source", "a text (where the shape came from)", source)
        if key == "collision":
            out.append(Shape(body=body, kind=kind, pose=pose, source=source, **sizes))
        else:  # a visual keeps no source
            out.append(Visual(body=body, kind=kind, pose=pose, **sizes))
    return tuple(out)
