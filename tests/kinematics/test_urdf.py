"""URDF in and out: D-H extraction by common normals, the FK acceptance check, the mesh-free export, refusals."""

import math
import re
from pathlib import Path

import numpy as np
import pytest
import pytorch_kinematics as pk
import torch

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics import load_family
from graphmatic_pl.kinematics import urdf as urdf_module
from graphmatic_pl.kinematics.urdf import family_from_urdf, read_urdf, robot_frames, urdf_text, write_urdf

ROBOTS = Path(__file__).parent / "robots"
UR5_ROS = ROBOTS / "ur5_ros.urdf"


def _tip(family, q):
    table = family.dh_table(np.array([j.nominal_length if j.length == "ad" else sum(j.length_range) / 2
                                      for j in family.joints]))
    return robot_frames(family, table, q)[:, -1]


def _q(family, count=300, seed=0):
    gen = torch.Generator().manual_seed(seed)
    low = torch.tensor([j.theta_range[0] for j in family.joints], dtype=torch.float64)
    high = torch.tensor([j.theta_range[1] for j in family.joints], dtype=torch.float64)
    return low + (high - low) * torch.rand(count, family.dof, generator=gen, dtype=torch.float64)


def test_ros_ur5_is_urs_published_table():
    # ROS's UR5 frames (axes along y, quarter turns in the joint origins) against UR's published standard D-H
    # (the bundled ur5): the same arm, the ROS base_link turned by 180 degrees about z; tool0 is the D-H frame 6.
    family = family_from_urdf(UR5_ROS, "base_link", "tool0")
    assert family.dof == 6
    ur5 = load_family("ur5")
    q = _q(family)
    turn = torch.diag(torch.tensor([-1.0, -1.0, 1.0, 1.0], dtype=torch.float64))
    assert _tip(family, q).numpy() == pytest.approx((turn @ _tip(ur5, q)).numpy(), abs=1e-9)
    # the joint values are the URDF's, and so are the limits: the shoulder's +-2 pi kept (multi-turn, not periodic)
    assert [j.theta_range for j in family.joints] == [pytest.approx((-2 * math.pi, 2 * math.pi))] + [
        pytest.approx((-math.pi, math.pi))] * 5
    assert not family.joints[0].is_periodic
    # the D-H lengths are UR's, up to sign (a sign of a is a choice of x, with theta_off)
    assert sorted(abs(v) for j in family.joints for v in (j.a[0], j.d[0]) if v) == pytest.approx(
        sorted([0.089159, 0.425, 0.39225, 0.10915, 0.09465, 0.0823]), abs=1e-12)


def test_extracted_family_matches_pytorch_kinematics_on_the_urdf():
    # pytorch_kinematics' own URDF loader (float32 joint origins): within 1e-6 of the extracted family
    family = family_from_urdf(UR5_ROS, "world", "tool0")
    # (pytorch_kinematics' parser knows no floating joint: the camera's branch is cut off first)
    text = re.sub(r'<joint name="camera_joint" type="floating">.*?</joint>', "", UR5_ROS.read_text(), flags=re.S)
    chain = pk.build_serial_chain_from_urdf(text, "tool0", "world").to(dtype=torch.float64)
    q = _q(family)
    reference = chain.forward_kinematics(q).get_matrix()
    assert (_tip(family, q) - reference).abs().max() < 1e-6


def _random_chain_urdf(axes_kind: str, seed: int) -> str:
    """A URDF of revolute joints with random origins, whose consecutive axes are parallel, intersecting, coincident
    or skew (in the child frame, the axis is (0, 0, 1) turned by the origin's rpy)."""
    rng = np.random.default_rng(seed)
    joints = []
    for i in range(5):
        if axes_kind == "skew" or i == 0:
            xyz, rpy = rng.normal(scale=0.2, size=3), rng.uniform(-3, 3, size=3)
        elif axes_kind == "parallel":
            xyz, rpy = np.r_[rng.normal(scale=0.2, size=2), 0.1], np.r_[0, 0, rng.uniform(-3, 3)]
        elif axes_kind == "intersecting":
            xyz, rpy = np.r_[0, 0, rng.uniform(0.05, 0.3)], np.r_[rng.uniform(0.3, 2.8), 0, 0]
        else:  # coincident: along the last axis, turned about it
            xyz, rpy = np.r_[0, 0, rng.uniform(-0.3, 0.3)], np.r_[0, 0, rng.uniform(-3, 3)]
        xyz, rpy = (" ".join(repr(float(v)) for v in values) for values in (xyz, rpy))
        joints.append(f'<joint name="j{i + 1}" type="revolute"><parent link="l{i}"/><child link="l{i + 1}"/>'
                      f'<origin xyz="{xyz}" rpy="{rpy}"/>'
                      f'<axis xyz="0 0 {-1 if i == 2 else 1}"/><limit lower="-2.5" upper="2.5"/></joint>')
    tip = '<joint name="tip" type="fixed"><parent link="l5"/><child link="tip"/>' \
          '<origin xyz="0.1 -0.05 0.2" rpy="0.3 0.2 0.1"/></joint>'
    links = "".join(f'<link name="l{i}"/>' for i in range(6)) + '<link name="tip"/>'
    return f'<robot name="random_{axes_kind}">{links}{"".join(joints)}{tip}</robot>'


@pytest.mark.parametrize("axes_kind", ["skew", "parallel", "intersecting", "coincident"])
@pytest.mark.parametrize("seed", [0, 1])
def test_extraction_reproduces_any_chain(tmp_path, axes_kind, seed):
    path = tmp_path / "arm.urdf"
    path.write_text(_random_chain_urdf(axes_kind, seed))
    family = family_from_urdf(path, "l0", "tip")  # raises unless the FK matches within 1e-9
    walk = read_urdf(path).chain("l0", "tip")
    q = _q(family, seed=seed + 7)
    assert (_tip(family, q) - walk.forward(q)).abs().max() < 1e-9
    # a joint whose axis points down in its frame (j3) still turns the same way: joint values carry over
    assert family.joints[2].theta_range == pytest.approx((-2.5, 2.5))
    if axes_kind == "intersecting":
        assert all(j.a[0] == 0 for j in family.joints[:4])


def test_a_wrong_row_is_named(tmp_path, monkeypatch):
    real = urdf_module.dh_from_chain

    def broken(chain):
        table, base, tool = real(chain)
        table.d[3] += 1e-6  # joint 5's axis moves by a micrometre
        return table, base, tool

    monkeypatch.setattr(urdf_module, "dh_from_chain", broken)
    with pytest.raises(UserInputError, match="joint 'wrist_2_joint' \\(joint 5\\)"):
        family_from_urdf(UR5_ROS, "base_link", "tool0")


@pytest.mark.parametrize("name", ["dof3", "dof6", "ur5", "ur10", "panda", "iiwa14", "puma560", "irb120"])
def test_export_reloads_in_pytorch_kinematics_and_the_float64_walk(tmp_path, name):
    family = load_family(name)
    rng = np.random.default_rng(3)
    table = family.dh_table(family.sample_link_lengths(rng))
    path = write_urdf(family, table, tmp_path / f"{name}.urdf", name)
    q = _q(family)
    expected = robot_frames(family, table, q)[:, -1]
    walk = read_urdf(path).chain("base_link", "tool0")
    assert (walk.forward(q) - expected).abs().max() < 1e-12
    chain = pk.build_serial_chain_from_urdf(path.read_text(), "tool0", "base_link").to(dtype=torch.float64)
    assert (chain.forward_kinematics(q).get_matrix() - expected).abs().max() < 1e-6
    # and back: the exported configuration is a family again, its joint values the same
    again = family_from_urdf(path, "base_link", "tool0")
    assert (_tip(again, q) - expected).abs().max() < 1e-9


def test_export_has_one_capsule_per_segment():
    family = load_family("ur5")
    table = family.dh_table(np.array([j.nominal_length for j in family.joints]))
    text = urdf_text(family, table, "ur5")
    segments = int(np.count_nonzero(table.a) + np.count_nonzero(table.d))
    # each as collision and as the same visual
    assert text.count("<cylinder") == 2 * segments and text.count("<sphere") == 4 * segments
    assert text.count("<collision>") == text.count("<visual>") == 3 * segments
    assert f'radius="{family.link_radius!r}"' in text and "mesh" not in text.split("-->", 1)[1]


@pytest.mark.parametrize("base, tip, expected", [
    ("base_link", "nope", "--tip link 'nope' does not exist"),
    ("nope", "tool0", "--base link 'nope' does not exist"),
    ("base_link", "camera", "joint 'camera_joint' is floating"),  # through `world`, their common ancestor
    ("wrist_3_link", "shoulder_link", "not below base link 'wrist_3_link', and between 'wrist_3_link' and their "
                                      "common ancestor 'shoulder_link' joint 'wrist_3_joint' moves"),
    ("tool0", "finger_right", "joint 'finger_right_joint' is a mimic joint"),
    ("world", "finger_right", "joint 'finger_right_joint' is a mimic joint"),
    ("world", "camera", "joint 'camera_joint' is floating"),
])
def test_bad_chains_are_refused_by_name(base, tip, expected):
    with pytest.raises(UserInputError, match=expected):
        family_from_urdf(UR5_ROS, base, tip)


def test_bad_files_are_refused(tmp_path):
    with pytest.raises(UserInputError, match="does not exist"):
        read_urdf(tmp_path / "missing.urdf")
    (tmp_path / "a.urdf").write_text("<robot><link name='a'>")
    with pytest.raises(UserInputError, match="is not XML"):
        read_urdf(tmp_path / "a.urdf")
    (tmp_path / "b.urdf").write_text("<sdf/>")
    with pytest.raises(UserInputError, match="expected <robot>"):
        read_urdf(tmp_path / "b.urdf")
    (tmp_path / "c.urdf").write_text('<robot><link name="a"/><link name="b"/><joint name="j" type="revolute">'
                                     '<parent link="a"/><child link="b"/><origin xyz="0 0"/></joint></robot>')
    with pytest.raises(UserInputError, match="joint 'j' origin xyz '0 0': expected 3 numbers"):
        read_urdf(tmp_path / "c.urdf")
    with pytest.raises(UserInputError, match="never crosses 0"):
        family_from_urdf(UR5_ROS, "base_link", "tool0", scale=(-0.2, 1.2))
    # a xacro file (a URDF macro), parsed or not: one line telling to run xacro first
    (tmp_path / "ur.urdf.xacro").write_text('<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="ur">'
                                            '<xacro:include filename="ur_macro.xacro"/><xacro:ur_robot/></robot>')
    (tmp_path / "macro.urdf").write_text('<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="ur">'
                                         '<xacro:property name="d1" value="0.089159"/><link name="a"/></robot>')
    (tmp_path / "broken.xacro").write_text('<robot xmlns:xacro="http://www.ros.org/wiki/xacro"><xacro:arg ')
    for name in ("ur.urdf.xacro", "macro.urdf", "broken.xacro"):
        with pytest.raises(UserInputError, match=r"is a xacro file \(a URDF macro\); run xacro first: `xacro "):
            read_urdf(tmp_path / name)


def _two_joint_urdf(second_rpy: str, tip_xyz: str = "0.1 0 0.2", name: str = "two") -> str:
    return (f'<robot name="{name}"><link name="a"/><link name="b"/><link name="c"/><link name="t"/>'
            '<joint name="j1" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 0 0.1"/>'
            '<axis xyz="0 0 1"/><limit lower="-3" upper="3"/></joint>'
            '<joint name="j2" type="revolute"><parent link="b"/><child link="c"/>'
            f'<origin xyz="0.3 0 0.2" rpy="{second_rpy}"/><axis xyz="0 0 1"/><limit lower="-3" upper="3"/></joint>'
            f'<joint name="tj" type="fixed"><parent link="c"/><child link="t"/><origin xyz="{tip_xyz}"/></joint>'
            '</robot>')


@pytest.mark.parametrize("tilt", ["1e-8", "1e-6", "1e-4", "3.14159265"])
def test_nearly_parallel_axes_are_solved_or_refused_in_one_line(tmp_path, tilt):
    # within round-off of parallel the lines' closest points are lost; a tilt of 1e-4 rad puts the common normal
    # kilometres away: either a family within 1e-9 or one clear line, never a traceback or a NaN
    path = tmp_path / "arm.urdf"
    path.write_text(_two_joint_urdf(f"0 {tilt} 0"))
    try:
        family = family_from_urdf(path, "a", "t")
    except UserInputError as err:
        # refused by name: an ill-conditioned row, or a tilt the parallel construction leaves out (a rounded pi)
        assert "nearly parallel" in str(err) and "'j1' and 'j2'" in str(err)
    else:
        walk = read_urdf(path).chain("a", "t")
        q = _q(family)
        assert (_tip(family, q) - walk.forward(q)).abs().max() < 1e-9


def test_small_offsets_and_odd_names_survive_the_family_file(tmp_path):
    # 50 micrometres is written 5.0e-05 (YAML 1.1 reads 5e-05 as a string); a robot called "yes" stays a name
    path = tmp_path / "arm.urdf"
    path.write_text(_two_joint_urdf("0.3 0.2 0.1", tip_xyz="5e-05 -3e-06 0.2", name="yes"))
    family = family_from_urdf(path, "a", "t")
    assert family.name == "yes"
    from graphmatic_pl.kinematics.urdf import _number, family_yaml

    assert re.search(r"[^.\d]\d+e[-+]", family_yaml(family)) is None  # every exponent has a dotted mantissa
    assert _number(5e-05) == "5.0e-05" and _number(-3e-10, 1e-15) == "-3.0e-10"
    assert _number(0.39225000000000004) == "0.39225"


@pytest.mark.parametrize("body, expected", [
    ('<link name="a"/><link/>', "a <link> without a name"),
    ('<link name="a"/><link name="b"/><joint name="j" type="fixed"><parent link="a"/><child link="b"/>'
     '<origin xyz="0 0 1e300"/></joint>', "magnitude at most"),
    ('<link name="a"/><link name="b"/><link name="c"/>'
     '<joint name="j1" type="fixed"><parent link="a"/><child link="b"/></joint>'
     '<joint name="j2" type="fixed"><parent link="c"/><child link="b"/></joint>', "child of two joints"),
    ('<link name="a"/><link name="b"/><joint name="j" type="revolute"><parent link="a"/><child link="b"/></joint>',
     "has no <limit>"),
])
def test_malformed_trees_are_refused(tmp_path, body, expected):
    path = tmp_path / "bad.urdf"
    path.write_text(f"<robot name='bad'>{body}</robot>")
    with pytest.raises(UserInputError, match=expected):
        read_urdf(path)


def test_a_loop_is_refused_not_walked_forever(tmp_path):
    path = tmp_path / "loop.urdf"
    path.write_text("<robot name='loop'><link name='a'/><link name='b'/><link name='c'/>"
                    "<joint name='j1' type='fixed'><parent link='b'/><child link='c'/></joint>"
                    "<joint name='j2' type='fixed'><parent link='c'/><child link='b'/></joint></robot>")
    with pytest.raises(UserInputError, match="form a loop"):
        read_urdf(path).chain("a", "c")


@pytest.mark.parametrize("tilt", ["2e-7", "1e-6", "5e-6", "1e-3"])
def test_a_calibrated_ur5_with_a_tilted_elbow_imports_exactly(tmp_path, tilt):
    """The ROS UR5 with its elbow axis turned by a hair about z (a calibrated URDF, angles rounded to a few digits):
    skew axes whose common normal is computed with one division by the sine, not by its square (which refused the
    first three tilts, 1.7e-9 past the 1e-9 check); the family's FK equals the URDF walk within 1e-9."""
    path = tmp_path / "ur5_tilted.urdf"
    path.write_text(UR5_ROS.read_text().replace('<origin xyz="0 -0.1197 0.425" rpy="0 0 0"/>',
                                                f'<origin xyz="0 -0.1197 0.425" rpy="0 0 {tilt}"/>'))
    family = family_from_urdf(path, "base_link", "tool0")
    walk = read_urdf(path).chain("base_link", "tool0")
    q = _q(family, count=1000, seed=3)
    assert (_tip(family, q) - walk.forward(q)).abs().max() < 1e-9


def test_a_base_frame_hung_below_base_link_is_taken_through_the_common_ancestor(tmp_path):
    """ROS's UR description: the controller's `base` frame is a child of `base_link` (a half turn about z), not an
    ancestor of `tool0`. The family from `base` to `tool0` is the chain from `base_link` seen from `base`."""
    path = tmp_path / "ur5_base.urdf"
    path.write_text(UR5_ROS.read_text().replace(
        '<link name="tool0"/>', '<link name="tool0"/><link name="base"/>').replace(
        "</robot>", '<joint name="base_link-base_fixed_joint" type="fixed"><parent link="base_link"/>'
                    '<child link="base"/><origin xyz="0 0 0" rpy="0 0 3.141592653589793"/></joint></robot>'))
    family = family_from_urdf(path, "base", "tool0")
    below = read_urdf(path).chain("base_link", "tool0")
    q = _q(family, count=500, seed=4)
    half_turn = torch.tensor([[-1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]], dtype=torch.float64)
    expected = torch.linalg.inv(half_turn) @ below.forward(q)  # tool0 in `base`: base^-1 (base_link -> tool0)
    assert (_tip(family, q) - expected).abs().max() < 1e-9


def test_joint_names_go_from_the_urdf_through_the_family_file_to_solve_and_back(tmp_path):
    from graphmatic_pl.ik.table import solve_table
    from graphmatic_pl.kinematics.family import Family
    from graphmatic_pl.kinematics.urdf import family_yaml

    names = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
             "wrist_3_joint")
    family = family_from_urdf(UR5_ROS, "base_link", "tool0")
    assert family.joint_names == names
    assert load_family("ur5").joint_names is None  # the bundled files name no joints: their digests unchanged
    (tmp_path / "arm.yaml").write_text(family_yaml(family))
    assert load_family(tmp_path / "arm.yaml").joint_names == names
    table = family.dh_table(np.array([j.nominal_length for j in family.joints]))
    exported = write_urdf(family, table, tmp_path / "arm.urdf", "arm")
    assert [j.name for j in read_urdf(exported).joints if j.type != "fixed"] == list(names)
    assert family_from_urdf(exported, "base_link", "tool0").joint_names == names  # and back in
    # solve writes the angles under the joint names too (analytic: no model needed)
    pytest.importorskip("eaik")
    import pandas as pd
    import pyarrow as pa

    from graphmatic_pl.kinematics.pose import pose_from_matrix

    q = _q(family, count=5, seed=5)
    chain_poses = torch.from_numpy(np.linalg.inv(family.base_matrix())) @ _tip(family, q) @ torch.from_numpy(
        np.linalg.inv(family.tool_matrix()))
    pose = pose_from_matrix(chain_poses).numpy()
    columns = {f"{k}_{i + 1}": np.full(5, getattr(table, k)[i]) for i in range(6)
               for k in ("a", "d", "alpha", "theta_off")}
    columns.update({c: pose[:, j] for j, c in enumerate(["x", "y", "z", "roll", "pitch", "yaw", "qw", "qx", "qy",
                                                         "qz"])})
    out = solve_table(None, pa.Table.from_pandas(pd.DataFrame(columns)), method="analytic", family=family).to_pandas()
    for i, name in enumerate(names):
        np.testing.assert_array_equal(out[name].to_numpy(), out[f"theta_{i + 1}"].to_numpy())
    with pytest.raises(UserInputError, match=r"joints\[\*\].name: expected a different name for every joint"):
        Family.from_dict({**family.to_dict(), "joints": [{**row, "name": "j"} for row in family.to_dict()["joints"]]})
    with pytest.raises(UserInputError, match=r"joints\[0\].name: expected the joint's name"):
        Family.from_dict({**family.to_dict(), "joints": [{**family.to_dict()["joints"][0], "name": "1 bad"},
                                                         *family.to_dict()["joints"][1:]]})


def test_the_export_writes_the_robots_limits_effort_and_velocity_back(tmp_path):
    """ROS's UR5 -> family -> URDF: every joint as the robot has it (revolute with its range, the +-2 pi shoulder
    included, its effort and velocity; the continuous wrist continuous), and back in to the same family."""
    family = family_from_urdf(UR5_ROS, "base_link", "tool0")
    table = family.dh_table(np.array([j.nominal_length for j in family.joints]))
    source = [j for j in read_urdf(UR5_ROS).chain("base_link", "tool0").moving]
    exported = [j for j in read_urdf(write_urdf(family, table, tmp_path / "arm.urdf", "arm")).joints
                if j.type != "fixed"]
    for a, b in zip(source, exported):
        assert (b.name, b.type, b.lower, b.upper, b.effort, b.velocity) == (a.name, a.type, a.lower, a.upper,
                                                                           a.effort, a.velocity)
    again = family_from_urdf(tmp_path / "arm.urdf", "base_link", "tool0")
    assert [(j.theta_range, j.effort, j.velocity, j.name) for j in again.joints] == [
        (j.theta_range, j.effort, j.velocity, j.name) for j in family.joints]
    # a family without them (the paper's): continuous full turns, placeholders where a limit is written
    dof3 = load_family("dof3")
    plain = read_urdf(write_urdf(dof3, dof3.dh_table(np.array([0.5, 0.3, 0.2])), tmp_path / "d3.urdf", "d3"))
    assert {j.type for j in plain.joints if j.type != "fixed"} == {"continuous"}


def test_review_cases_of_the_urdf_path(tmp_path):
    """A continuous joint with effort and velocity stays continuous on export; a revolute range of +-100 rad (an
    "unlimited" joint) becomes one periodic turn; a base below the common ancestor through two non-symmetric fixed
    joints (a half turn is its own inverse and cannot tell T from T^-1); joint names that are solve's own columns."""
    from graphmatic_pl.kinematics.family import Family

    wrist = '<origin xyz="0 0 0.09465" rpy="0 0 0"/>\n    <axis xyz="0 1 0"/>\n'
    text = UR5_ROS.read_text().replace(wrist + "  </joint>",
                                       wrist + '    <limit effort="28" velocity="3.2"/>\n  </joint>')
    text = text.replace('<limit lower="-3.141592653589793" upper="3.141592653589793" effort="150" velocity="3.15"/>',
                        '<limit lower="-100" upper="100" effort="150" velocity="3.15"/>', 1)
    text = text.replace('<link name="tool0"/>', '<link name="tool0"/><link name="mid"/><link name="base"/>').replace(
        "</robot>", '<joint name="to_mid" type="fixed"><parent link="base_link"/><child link="mid"/>'
                    '<origin xyz="0.1 -0.2 0.05" rpy="0.3 0 0.7"/></joint>'
                    '<joint name="to_base" type="fixed"><parent link="mid"/><child link="base"/>'
                    '<origin xyz="0 0.1 0" rpy="0 0.4 0"/></joint></robot>')
    path = tmp_path / "ur5_cases.urdf"
    path.write_text(text)
    family = family_from_urdf(path, "base_link", "tool0")
    assert family.joints[1].theta_range == pytest.approx((-math.pi, math.pi)) and family.joints[1].is_periodic
    table = family.dh_table(np.array([j.nominal_length for j in family.joints]))
    exported = {j.name: j for j in read_urdf(write_urdf(family, table, tmp_path / "out.urdf", "out")).joints}
    assert exported["wrist_3_joint"].type == "continuous" and exported["wrist_3_joint"].effort == 28.0
    assert exported["shoulder_lift_joint"].type == "continuous"  # +-100 rad: "unlimited"
    assert exported["elbow_joint"].type == "revolute"
    # the base two fixed joints below base_link
    hung = family_from_urdf(path, "base", "tool0")
    model = read_urdf(path)
    mid = next(j for j in model.joints if j.name == "to_mid").origin()
    base = next(j for j in model.joints if j.name == "to_base").origin()
    q = _q(hung, count=200, seed=6)
    expected = torch.from_numpy(np.linalg.inv(mid @ base)) @ model.chain("base_link", "tool0").forward(q)
    assert (_tip(hung, q) - expected).abs().max() < 1e-9
    for reserved in ("converged", "target", "theta_2", "near_1", "x"):
        rows = family.to_dict()["joints"]
        with pytest.raises(UserInputError, match="a name that is not one of solve's own columns"):
            Family.from_dict({**family.to_dict(), "joints": [{**rows[0], "name": reserved}, *rows[1:]]})


def test_renaming_a_joint_keeps_the_familys_digest():
    """Names, types, effort and velocity describe the robot and change no sample: the digest that names datasets
    leaves them out (so a renamed joint keeps its data); the D-H rows and limits stay in."""
    from graphmatic_pl.kinematics.family import Family

    family = family_from_urdf(UR5_ROS, "base_link", "tool0")
    rows = family.to_dict()["joints"]
    renamed = Family.from_dict({**family.to_dict(), "joints": [{**rows[0], "name": "pan", "effort": 1.0}, *rows[1:]]})
    assert renamed.joints[0].name == "pan" and renamed.digest() == family.digest()
    moved = Family.from_dict({**family.to_dict(), "joints": [{**rows[0], "theta": [-3.0, 3.0]}, *rows[1:]]})
    assert moved.digest() != family.digest()
