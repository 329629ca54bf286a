"""``python -m graphmatic_pl family {list,show,from-urdf,to-urdf}``: families in and out of URDF
(:mod:`graphmatic_pl.kinematics.urdf`).

* ``family list``: the bundled families.
* ``family show NAME|FILE``: a family's standard D-H rows, base, tool and the nominal (or middle) tip pose.
* ``family from-urdf robot.urdf --base LINK --tip LINK --scale 0.8 1.2 -o arm.yaml``: a URDF chain as a family,
  written only when its FK matches the URDF's within 1e-9 m and rad on 1,000 random joint vectors.
* ``family to-urdf arm.yaml|DATASET_FOLDER [--config-id K] -o arm_K.urdf``: one configuration as a mesh-free URDF;
  of a family file, configuration K as ``generate`` with the same ``--configs``, ``--validation-configs`` and
  ``--seed`` draws it (without ``--config-id``: the nominal robot, or every range's middle for the paper's
  families); of a dataset, configuration K of its manifest.

Nothing is written unless the whole command succeeds (a temporary file renamed into place).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from pathlib import Path

from graphmatic_pl.cli._parser import OneLineParser
from graphmatic_pl.errors import UserInputError

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="python -m graphmatic_pl family",
                           description="Manipulator families: list, show, import from URDF, export to URDF.")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    commands.add_parser("list", help="the bundled families")
    show = commands.add_parser("show", help="a family's standard D-H rows")
    show.add_argument("family", help="a bundled family's name or a family YAML file")

    read = commands.add_parser("from-urdf", help="a URDF's chain from --base to --tip as a family file",
                               formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    read.add_argument("urdf", type=Path, help="the URDF file")
    read.add_argument("--base", required=True, help="the chain's base link (the family's base frame)")
    read.add_argument("--tip", required=True, help="the chain's tip link (the family's tool frame)")
    read.add_argument("--scale", nargs=2, type=float, default=[1.0, 1.0], metavar=("LO", "HI"),
                      help="every row's a and d scaled by a factor in [LO, HI] per configuration (1 1: the robot "
                           "alone)")
    read.add_argument("--name", default=None, help="the family's name (default: the URDF's robot name)")
    read.add_argument("--link-radius", type=float, default=0.05,
                      help="collision capsule radius around the D-H segments, metres (--collision capsules)")
    read.add_argument("--collision", choices=("urdf", "capsules"), default=None,
                      help="the collision model: urdf, the links' own <collision> shapes (box, cylinder, sphere, "
                           "capsule; a mesh as the capsule of its vertices, with the 'mesh' extra), which fit the "
                           "robot itself (--scale 1 1); capsules, of --link-radius around the D-H segments; default: "
                           "urdf where the links have shapes and --scale is 1 1, else capsules")
    read.add_argument("--mesh-dir", type=Path, default=None,
                      help="where package:// meshes are found (DIR/PKG/... or DIR/...); default: a folder named PKG "
                           "at or above the URDF's")
    read.add_argument("-o", "--output", required=True, type=Path, help="the family YAML file to write")

    write = commands.add_parser("to-urdf", help="one configuration of a family or dataset as a mesh-free URDF",
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    write.add_argument("source", help="a bundled family's name, a family YAML file, or a dataset folder")
    write.add_argument("--config-id", type=int, default=None,
                       help="the configuration (default for a family: the nominal robot)")
    write.add_argument("--configs", type=int, default=10, help="as generate's, to draw configuration K of a family")
    write.add_argument("--validation-configs", type=int, default=10, help="as generate's")
    write.add_argument("--seed", type=int, default=0, help="as generate's")
    write.add_argument("--name", default=None, help="the robot name in the URDF (default: FAMILY_K)")
    write.add_argument("-o", "--output", required=True, type=Path, help="the URDF file to write")
    return parser


def _output(path: Path) -> Path:
    if not path.parent.is_dir():
        raise UserInputError(f"--output '{path}': folder '{path.parent}' does not exist")
    if path.is_dir():
        raise UserInputError(f"--output '{path}' is a folder; expected a file name")
    return path


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def _from_urdf(args: argparse.Namespace) -> int:
    from graphmatic_pl.kinematics.urdf import family_from_urdf, family_yaml

    output = _output(args.output)
    if not (args.link_radius > 0 and math.isfinite(args.link_radius)):
        raise UserInputError(f"--link-radius {args.link_radius:g}: expected a radius > 0 (metres)")
    if args.mesh_dir is not None and not args.mesh_dir.is_dir():
        raise UserInputError(f"--mesh-dir '{args.mesh_dir}' is not a folder")
    notes: list[str] = []
    family = family_from_urdf(args.urdf, args.base, args.tip, tuple(args.scale), name=args.name,
                              link_radius=args.link_radius, collision=args.collision, mesh_dir=args.mesh_dir,
                              notes=notes)
    _atomic_write(output, family_yaml(family, source=args.urdf.name))
    if family.shapes:
        from graphmatic_pl.data.collision import LinkGeometry

        # a pair only the capsules always meet: every sample would collide (docs/robots.md)
        coarse = LinkGeometry.for_family(family, family.nominal_table()).coarse
        if coarse:
            notes.append(f"the capsules of bodies {', '.join(f'{i}-{j}' for i, j in coarse)} meet in every pose "
                         "though their shapes do not (a capsule far larger than its shape): every sample would "
                         "collide; split that shape into smaller ones, or --collision capsules")
        meshes = sum(shape.source is not None for shape in family.shapes)
        collision = (f"collision: the URDF's {len(family.shapes)} shapes"
                     + (f" ({meshes} meshes as the capsules of their vertices)" if meshes else ""))
    else:
        collision = f"collision: capsules of {args.link_radius:g} m around the D-H segments"
    collision += "".join(f" ({note})" for note in notes)
    print(f"{output}: {family.dof} joints from '{args.base}' to '{args.tip}', FK within 1e-9 of the URDF's; "
          f"scale {args.scale[0]:g}-{args.scale[1]:g}; {collision}")
    return 0


def _source(args: argparse.Namespace):
    """``(family, table, name)`` of the configuration to export."""
    import numpy as np

    from graphmatic_pl.kinematics.family import DH_FIELDS, DHTable, Family, load_family

    folder = Path(args.source)
    manifest_path = folder / "manifest.json"
    if folder.is_dir():
        if not manifest_path.is_file():
            raise UserInputError(f"'{args.source}' is a folder without manifest.json; expected a dataset folder, a "
                                 "family file or a bundled family's name")
        try:
            manifest = json.loads(manifest_path.read_text())
            family = Family.from_dict(manifest["family"], source=str(manifest_path))
            configurations = {c["config_id"]: c for c in manifest["configurations"]}
        except (json.JSONDecodeError, KeyError, TypeError) as err:
            raise UserInputError(f"'{manifest_path}' is not a dataset manifest ({err})") from None
        if args.config_id is None or args.config_id not in configurations:
            given = "no --config-id" if args.config_id is None else f"--config-id {args.config_id}"
            raise UserInputError(f"{given}: expected one of the dataset's configurations "
                                 f"{', '.join(map(str, sorted(configurations)))}")
        conf = configurations[args.config_id]
        table = DHTable(**{k: np.array(conf["dh"][k], dtype=np.float64) for k in DH_FIELDS})
        return family, table, f"{family.name}_{args.config_id}"
    family = load_family(args.source)
    if args.config_id is None:
        return family, family.nominal_table(), f"{family.name}_nominal"
    from graphmatic_pl.data.generate import GenerationSpec, plan_configurations

    spec = GenerationSpec(family=family, samples_per_config=1, configs=args.configs,
                          validation_configs=args.validation_configs, seed=args.seed)
    spec.validate()
    plans = {p.config_id: p for p in plan_configurations(spec)}
    if args.config_id not in plans:
        raise UserInputError(f"--config-id {args.config_id}: expected one of {', '.join(map(str, sorted(plans)))} "
                             f"(--configs {args.configs}, --validation-configs {args.validation_configs})")
    return family, family.dh_table(np.array(plans[args.config_id].lengths)), f"{family.name}_{args.config_id}"


def _to_urdf(args: argparse.Namespace) -> int:
    from graphmatic_pl.kinematics.urdf import urdf_text

    output = _output(args.output)
    family, table, name = _source(args)
    _atomic_write(output, urdf_text(family, table, args.name or name))
    print(f"{output}: {name}, {family.dof} joints, base_link to tool0")
    return 0


def _show(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from graphmatic_pl.kinematics.family import load_family
    from graphmatic_pl.kinematics.urdf import robot_frames

    family = load_family(args.family)
    slides = sum(j.prismatic for j in family.joints)
    kinds = f"{family.dof - slides} revolute and {slides} prismatic" if slides else f"{family.dof} revolute"
    print(f"{family.name}: {kinds} joints, length sampling '{family.length_sampling}', digest {family.digest()}")
    print("joint  theta (deg)          theta_off   a (m)      d (m)      alpha  varies"
          + ("   (a prismatic joint: its travel, m)" if slides else ""))
    for i, j in enumerate(family.joints, 1):
        lo, hi = j.theta_range if j.prismatic else np.degrees(j.theta_range)
        varies = (f"x [{j.scale[0]:g}, {j.scale[1]:g}]" if j.length == "ad"
                  else f"{j.length} in [{j.length_range[0]:g}, {j.length_range[1]:g}] m")
        a = j.a[0] if j.a[0] == j.a[1] else float("nan")
        d = j.d[0] if j.d[0] == j.d[1] else float("nan")
        print(f"{i:>5}  [{lo:8.2f}, {hi:8.2f}]  {np.degrees(j.theta_off):9.2f}  {a:9.5f}  {d:9.5f}  "
              f"{np.degrees(j.alpha):6.1f}  {varies}")
    for key in ("base", "tool"):
        value = getattr(family, key)
        if value is not None:
            xyz = [round(float(v), 6) for v in value[0]]
            rpy = [round(float(v), 4) for v in np.degrees(value[1])]
            print(f"{key}: xyz {xyz} m, rpy {rpy} deg")
    tip = robot_frames(family, family.nominal_table(), torch.zeros(1, family.dof, dtype=torch.float64))[0, -1]
    print(f"tool position at theta = 0 ({'nominal' if family.length_sampling == 'scale' else 'middle'} lengths): "
          f"{[round(float(v), 6) + 0.0 for v in tip[:3, 3]]} m")
    return 0


def main(argv: Sequence[str]) -> int:
    """Run ``family``; ``argv`` is the command line from the subcommand on (``["family", "from-urdf", ...]``)."""
    args = _parser().parse_args(list(argv[1:]))
    if args.command == "list":
        from graphmatic_pl.kinematics.family import bundled_families, load_family

        for name in bundled_families():
            family = load_family(name)
            print(f"{name}: {family.dof} joints, length sampling '{family.length_sampling}'")
        return 0
    return {"show": _show, "from-urdf": _from_urdf, "to-urdf": _to_urdf}[args.command](args)
