"""The robot's masses: bodies' inertias combined by hand-worked values, read from the example URDF per body, kept
through the family file and written back by ``to-urdf`` (pytorch_kinematics' parser reads the export)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import pytorch_kinematics as pk

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics import load_family
from graphmatic_pl.kinematics.family import Family
from graphmatic_pl.kinematics.inertia import combine, inertia_matrix
from graphmatic_pl.kinematics.urdf import family_from_urdf, urdf_text
from tests.conftest import fixed_family

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "ur5e" / "urdf" / "ur5e.urdf"


def test_two_point_masses_and_a_rod_combine_by_the_parallel_axis_theorem():
    # 1 kg at (+-1, 0, 0), no inertia of their own: 2 kg at the origin, I = diag(0, 2, 2)
    both = combine(3, [(1.0, np.array([1.0, 0, 0]), np.zeros((3, 3))), (1.0, np.array([-1.0, 0, 0]), np.zeros((3, 3)))])
    assert both.body == 3 and both.mass == 2.0 and np.allclose(both.com, 0)
    assert np.allclose(inertia_matrix(both.inertia), np.diag([0.0, 2.0, 2.0]), atol=1e-15)
    # and a 3 kg rod along z (I = diag(1, 1, 0)) at (0, 0, 2): com (0, 0, 1.2); about it the masses at distance
    # sqrt(1 + 1.44) and the rod at 0.8: ixx = 2 * 1.44 + (1 + 3 * 0.64), iyy = 2 * (1 + 1.44) + (1 + 3 * 0.64), izz = 2
    rod = (3.0, np.array([0.0, 0, 2]), np.diag([1.0, 1.0, 0.0]))
    three = combine(0, [(1.0, np.array([1.0, 0, 0]), np.zeros((3, 3))),
                        (1.0, np.array([-1.0, 0, 0]), np.zeros((3, 3))), rod])
    assert three.mass == 5.0 and np.allclose(three.com, [0, 0, 1.2])
    assert np.allclose(inertia_matrix(three.inertia), np.diag([2 * 1.44 + 2.92, 2 * 2.44 + 2.92, 2.0]), atol=1e-12)


def test_the_example_keeps_a_mass_per_body():
    pytest.importorskip("trimesh")
    family = family_from_urdf(EXAMPLE, "base", "tool0")
    assert [m.body for m in family.inertias] == [0, 1, 2, 3, 4, 5, 6]
    assert [m.mass for m in family.inertias] == [4.0, 3.761, 8.058, 2.846, 1.37, 1.3, 0.365 + 0.5]
    # body 6 = wrist_3_link (0.365 kg, solid cylinder r 0.045 h 0.04, 0.02 m below its frame) + tool0's gripper box
    # (0.5 kg, 0.06 x 0.09 x 0.12 m, 0.06 m out along the same z): com 0.02624 m out; izz the two own izz; ixx, iyy
    # their own plus m d^2 about the common centre (tool0's x is the wrist's y turned, so the box's 0.09 m side lies
    # along the body's x)
    six = family.inertias[-1]
    z = (0.365 * -0.02 + 0.5 * 0.06) / 0.865
    assert np.allclose(six.com, [0, 0, z], atol=1e-12)
    cylinder_xx = 0.365 * (3 * 0.045 ** 2 + 0.04 ** 2) / 12
    shift = 0.365 * (z + 0.02) ** 2 + 0.5 * (0.06 - z) ** 2
    box = {"x": 0.5 * (0.09 ** 2 + 0.12 ** 2) / 12, "y": 0.5 * (0.06 ** 2 + 0.12 ** 2) / 12}
    ixx, ixy, ixz, iyy, iyz, izz = six.inertia
    # (the example's inertias are typed to 6 digits)
    assert izz == pytest.approx(0.365 * 0.045 ** 2 / 2 + 0.5 * (0.06 ** 2 + 0.09 ** 2) / 12, abs=1e-9)
    assert sorted([ixx, iyy]) == pytest.approx(sorted([cylinder_xx + shift + box["x"], cylinder_xx + shift + box["y"]]),
                                               abs=1e-9)
    assert max(abs(ixy), abs(ixz), abs(iyz)) < 1e-9


def test_the_export_writes_the_masses_pytorch_kinematics_reads(tmp_path):
    pytest.importorskip("trimesh")
    family = family_from_urdf(EXAMPLE, "base", "tool0")
    table = family.dh_table(np.array([j.nominal_length for j in family.joints]))
    text = urdf_text(family, table, "ur5e")
    assert text.count("<inertial>") == 7 and "no inertial" not in text
    # the base's mass on a child of the root link, which KDL would ignore
    root = text.split('<link name="base_link">', 1)[1].split("</link>", 1)[0]
    assert "<inertial>" not in root and '<link name="base_link_inertia">' in text
    chain = pk.build_serial_chain_from_urdf(text, "tool0", "base_link")
    assert len(chain.get_joint_parameter_names()) == 6
    plain = urdf_text(load_family("ur5"), table, "ur5")
    assert "<inertial>" not in plain and "no inertial (the family holds no masses)" in plain


def test_a_family_file_reads_masses_in_its_units_and_keeps_them_out_of_the_digest():
    raw = fixed_family(units={"length": "cm", "angle": "rad"}, inertial=[
        {"body": 2, "mass": 8.058, "com": [-21.25, 0, 13.8], "inertia": [100, 0, 0, 1200, 0, 1200]}])
    for row in raw["joints"]:
        row.update(a=row["a"] * 100, d=row["d"] * 100)
    family = Family.from_dict(raw)
    (mass,) = family.inertias
    assert np.allclose(mass.com, [-0.2125, 0, 0.138]) and np.allclose(mass.inertia, [0.01, 0, 0, 0.12, 0, 0.12])
    assert Family.from_dict(family.to_dict()).inertias == family.inertias
    del raw["inertial"]
    assert family.digest() == Family.from_dict(raw).digest()


@pytest.mark.parametrize("inertial, expected", [
    ([{"body": 2, "mass": 0, "com": [0, 0, 0], "inertia": [1, 0, 0, 1, 0, 1]}],
     r"inertial\[0\].mass: expected a mass"),
    ([{"body": 9, "mass": 1, "com": [0, 0, 0], "inertia": [1, 0, 0, 1, 0, 1]}],
     r"inertial\[0\].body: expected a body"),
    ([{"body": 1, "mass": 1, "com": [0, 0], "inertia": [1, 0, 0, 1, 0, 1]}],
     r"inertial\[0\].com: expected a list of 3"),
    ([{"body": 1, "mass": 1, "com": [0, 0, 0], "inertia": [1, 5, 0, 1, 0, 1]}], "positive semi-definite"),
    ([{"body": 1, "mass": 1, "com": [0, 0, 0]}], r"inertial\[0\]: expected the keys body, mass, com, inertia"),
])
def test_malformed_masses_are_refused_by_name(inertial, expected):
    with pytest.raises(UserInputError, match=expected):
        Family.from_dict(fixed_family(inertial=inertial))


def test_bad_or_tiny_masses_and_modified_tables(tmp_path):
    """An inertia that is not positive semi-definite on a chain link: the masses are not kept, the link named in the
    note (the import stands); a body of 1e-13 kg is written to the family file and read back as it is; a modified
    table's file with masses is refused (its frames are not the standard ones it becomes)."""
    pytest.importorskip("trimesh")
    folder = tmp_path / "ur5e" / "urdf"
    folder.mkdir(parents=True)
    (folder.parent / "meshes").symlink_to(EXAMPLE.parents[1] / "meshes")
    bad = folder / "bad.urdf"
    bad.write_text(EXAMPLE.read_text().replace('ixx="0.00147275" ixy="0"', 'ixx="0.00147275" ixy="0.5"'))
    notes: list[str] = []
    family = family_from_urdf(bad, "base", "tool0", notes=notes)
    assert not family.inertias and len(family.shapes) == 9
    assert any("link 'wrist_1_link' inertial: inertia" in note and "positive semi-definite" in note for note in notes)
    tiny = folder / "tiny.urdf"
    tiny.write_text(EXAMPLE.read_text().replace('<mass value="1.37"/>', '<mass value="1e-13"/>'))
    assert family_from_urdf(tiny, "base", "tool0").inertias[4].mass == 1e-13
    raw = fixed_family("panda", convention="modified",  # its rows, read as a modified table's
                       inertial=[{"body": 1, "mass": 1, "com": [0, 0, 0], "inertia": [1, 0, 0, 1, 0, 1]}])
    with pytest.raises(UserInputError, match="inertial: expected masses in a standard D-H family's frames"):
        Family.from_dict(raw)


def test_masses_need_one_robot():
    pytest.importorskip("trimesh")
    notes: list[str] = []
    assert not family_from_urdf(EXAMPLE, "base", "tool0", scale=(0.8, 1.2), notes=notes).inertias
    assert any("masses fit the robot itself" in note for note in notes)
    raw = load_family("ur5e").to_dict()
    raw["inertial"] = [{"body": 1, "mass": 1, "com": [0, 0, 0], "inertia": [1, 0, 0, 1, 0, 1]}]
    with pytest.raises(UserInputError, match="the robot's masses fit one robot"):
        Family.from_dict(raw)
    assert math.isfinite(sum(m.mass for m in family_from_urdf(EXAMPLE, "base", "tool0").inertias))
