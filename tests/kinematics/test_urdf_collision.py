"""A URDF's own collision shapes: read per link, put on the chain's bodies, posed in their D-H frames (checked against
an independent walk of the URDF's links), written back by ``to-urdf`` and read again within 1e-9, and refused by name
where they cannot be read. The example robot (``examples/ur5e``) has primitives, a Drake capsule and three meshes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from graphmatic_pl.data.collision import LinkGeometry
from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics import load_family
from graphmatic_pl.kinematics.dh import dh_frames
from graphmatic_pl.kinematics.family import transform_matrix
from graphmatic_pl.kinematics.shapes import mesh_capsule
from graphmatic_pl.kinematics.urdf import chain_bodies, family_from_urdf, read_urdf, urdf_text, write_urdf
from tests.conftest import run_main

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "ur5e" / "urdf" / "ur5e.urdf"
UR5_ROS = Path(__file__).parent / "robots" / "ur5_ros.urdf"
BUNDLED = ("ur5", "ur5e", "ur10", "ur10e", "panda", "iiwa14", "puma560", "irb120")

pytest.importorskip("trimesh")  # the example's meshes: the `mesh` extra, which CI installs


def _link_poses(model, q: dict[str, float]) -> dict[str, np.ndarray]:
    """Every link's pose in the root's frame, by walking the joints (origin, then the joint's rotation about its
    axis): independent of the package's chain and D-H code."""
    by_child = {j.child: j for j in model.joints}
    poses: dict[str, np.ndarray] = {}

    def pose(link: str) -> np.ndarray:
        if link not in poses:
            joint = by_child.get(link)
            if joint is None:
                poses[link] = np.eye(4)
            else:
                turn = np.eye(4)
                turn[:3, :3] = Rotation.from_rotvec(np.array(joint.axis) * q.get(joint.name, 0.0)).as_matrix()
                poses[link] = pose(joint.parent) @ transform_matrix(joint.xyz, joint.rpy) @ turn
        return poses[link]

    for link in model.links:
        pose(link)
    return poses


def _nominal(family):
    return family.dh_table(np.array([j.nominal_length for j in family.joints]))


def test_the_example_links_belong_to_their_bodies():
    model = read_urdf(EXAMPLE)
    bodies = chain_bodies(model, model.chain("base", "tool0"))
    assert {link: body for link, (body, _) in bodies.items()} == {
        "base": 0, "base_link": 0, "base_link_inertia": 0, "shoulder_link": 1, "upper_arm_link": 2,
        "forearm_link": 3, "wrist_1_link": 4, "wrist_2_link": 5, "wrist_3_link": 6, "flange": 6, "tool0": 6}


def test_the_shapes_move_with_their_links_as_the_urdf_says():
    model = read_urdf(EXAMPLE)
    family = family_from_urdf(EXAMPLE, "base", "tool0")
    assert len(family.shapes) == len(model.collisions) == 9
    # the meshes (the round base and wrist 3 as spheres) and the Drake capsule
    assert [s.kind for s in family.shapes] == ["sphere", "capsule", "capsule", "cylinder", "sphere", "cylinder",
                                               "cylinder", "sphere", "box"]
    table, base = _nominal(family), torch.from_numpy(family.base_matrix())
    rng = np.random.default_rng(0)
    names = [j.name for j in family.joints]
    chain = model.chain("base", "tool0")
    root_in_base = np.linalg.inv(_link_poses(model, {})["base"])  # the walk's root is base_link, the chain's base
    for values in rng.uniform(-6, 6, (20, 6)):
        walk = _link_poses(model, dict(zip(names, values)))
        frames = (base @ dh_frames(torch.tensor(values[None]), table))[0].numpy()
        for shape, collision in zip(family.shapes, model.collisions):
            expected = root_in_base @ walk[collision.link] @ collision.origin
            got = frames[shape.body] @ shape.matrix()
            if collision.kind == "mesh":  # the capsule of the mesh's vertices, in the mesh's frame
                start, end, radius = mesh_capsule(str(EXAMPLE.parents[1] / collision.file.split("ur5e/")[1]))
                ends = [got @ [0, 0, z, 1] for z in (-shape.length / 2, shape.length / 2)]
                mesh_ends = [expected @ [*p, 1] for p in (start, end)]
                gap = min(np.abs(np.array(ends) - mesh_ends).max(), np.abs(np.array(ends[::-1]) - mesh_ends).max())
                assert gap < 1e-9 and shape.radius == pytest.approx(radius, abs=1e-12)
            else:
                assert np.abs(got - expected).max() < 1e-9, (collision.link, collision.kind)
    assert chain.dof == 6


def _kind(shape) -> str:
    """A capsule of no length (a round mesh's) is written, and read back, as a sphere."""
    return "sphere" if shape.kind == "capsule" and shape.length == 0 else shape.kind


def _same_shapes(one, two, tol: float = 1e-9) -> None:
    assert len(one.shapes) == len(two.shapes)
    for a, b in zip(sorted(one.shapes, key=lambda s: (s.body, _kind(s))),
                    sorted(two.shapes, key=lambda s: (s.body, _kind(s)))):
        assert (a.body, _kind(a)) == (b.body, _kind(b))
        assert a.radius == pytest.approx(b.radius, abs=tol) and a.length == pytest.approx(b.length, abs=tol)
        assert np.allclose(a.size, b.size, atol=tol, rtol=0)
        ends_a, ends_b = a.capsule()[:2], b.capsule()[:2]
        assert min(max(np.abs(ends_a[0] - ends_b[0]).max(), np.abs(ends_a[1] - ends_b[1]).max()),
                   max(np.abs(ends_a[0] - ends_b[1]).max(), np.abs(ends_a[1] - ends_b[0]).max())) < tol
        if a.kind == "box":  # a box's turn about its axis matters too
            assert np.abs(a.matrix() - b.matrix()).max() < tol


def _same_family(one, two, tol: float = 1e-9) -> None:
    for field in ("a", "d", "alpha", "theta_off"):
        assert np.abs(getattr(_nominal(one), field) - getattr(_nominal(two), field)).max() < tol
    assert np.abs(one.base_matrix() - two.base_matrix()).max() < tol
    assert np.abs(one.tool_matrix() - two.tool_matrix()).max() < tol
    for a, b in zip(one.joints, two.joints):
        assert np.allclose(a.theta_range, b.theta_range, atol=tol, rtol=0)
        assert (a.name, a.effort, a.velocity, a.prismatic) == (b.name, b.effort, b.velocity, b.prismatic)
    if one.shapes:
        _same_shapes(one, two, tol)
    if one.visuals:  # (a family without: the export draws its collisions, which the import then keeps as visuals)
        assert [(v.kind, v.body, v.file, v.scale, v.size) for v in one.visuals] == \
            [(v.kind, v.body, v.file, v.scale, v.size) for v in two.visuals]
    for a, b in zip(one.visuals, two.visuals):
        assert np.abs(a.matrix() - b.matrix()).max() < tol
        assert a.radius == pytest.approx(b.radius, abs=tol) and a.length == pytest.approx(b.length, abs=tol)
    assert len(one.inertias) == len(two.inertias)
    for a, b in zip(one.inertias, two.inertias):
        assert a.body == b.body and a.mass == pytest.approx(b.mass, abs=tol)
        assert np.allclose(a.com, b.com, atol=tol, rtol=0) and np.allclose(a.inertia, b.inertia, atol=tol, rtol=0)
    _same_collision(one, two, tol)


def _same_collision(one, two, tol: float = 1e-9) -> None:
    """The same collision model: segments, radii and pairs (a family without shapes: its D-H capsules, which the
    export writes and the import reads back as shapes)."""
    geometry = [LinkGeometry.for_family(f, _nominal(f)) for f in (one, two)]
    q = torch.from_numpy(np.random.default_rng(5).uniform(-3, 3, (50, one.dof)))
    # in the robot's base frame: a re-import may choose other D-H frames (a sign, a turn of frame 0 in `base`)
    ends = [geo.endpoints(q).numpy() @ f.base_matrix()[:3, :3].T + f.base_matrix()[:3, 3]
            for geo, f in zip(geometry, (one, two))]
    assert np.abs(ends[0] - ends[1]).max() < tol
    assert np.abs(geometry[0].segment_radii() - geometry[1].segment_radii()).max() < tol
    assert np.array_equal(geometry[0].pairs, geometry[1].pairs)
    assert np.array_equal(geometry[0].ground, geometry[1].ground)


def _round_trip(family, tmp_path: Path, name: str):
    path = write_urdf(family, _nominal(family), tmp_path / f"{name}.urdf", name)
    return family_from_urdf(path, "base_link", "tool0")


@pytest.mark.parametrize("source", ["example", "tilted", "scara", *BUNDLED])
def test_from_urdf_to_urdf_from_urdf_within_1e_9(tmp_path, source):
    """The round trip of the issue: every bundled robot (exported, then imported: its D-H capsules become shapes) and
    the imported example (meshes), tilted UR5 (an elbow turned by 1e-6 rad) and SCARA (a prismatic quill) give the
    same family back."""
    if source == "example":
        first = family_from_urdf(EXAMPLE, "base", "tool0")
    elif source == "scara":
        first = family_from_urdf(REPO / "examples" / "scara" / "scara.urdf", "base_link", "tool0")
        assert first.prismatic is not None and len(first.shapes) == 5
    elif source == "tilted":
        path = tmp_path / "tilted.urdf"
        path.write_text(UR5_ROS.read_text().replace('<origin xyz="0 -0.1197 0.425" rpy="0 0 0"/>',
                                                    '<origin xyz="0 -0.1197 0.425" rpy="0 0 1e-6"/>'))
        first = family_from_urdf(path, "base_link", "tool0")
    else:
        first = _round_trip(load_family(source), tmp_path, f"{source}_0")
        assert first.shapes  # the export's capsules, read back as capsules: the bundled robot's collision model
        _same_collision(load_family(source), first)
    second = _round_trip(first, tmp_path, f"{source}_1")
    _same_family(first, second)


def test_the_export_writes_every_shape_and_the_robots_visuals():
    family = family_from_urdf(EXAMPLE, "base", "tool0")
    text = urdf_text(family, _nominal(family), "ur5e")
    body = text.split("-->", 1)[1]
    # 2 capsules (the upper arm's, the shoulder mesh's) as a cylinder and two spheres; 3 cylinders; 3 spheres (the
    # forearm's and the round base and wrist 3 meshes' capsules of no length); 1 box: 2 x 3 + 7 elements; and the
    # URDF's own 5 visuals (3 meshes by name), not copies of the collisions
    assert body.count("<collision>") == 13 and body.count("<visual>") == 5 and body.count("<mesh") == 3
    assert body.count("<box") == 2 and body.count("<inertial>") == 7
    plain = urdf_text(load_family("ur5"), _nominal(load_family("ur5")), "ur5").split("-->", 1)[1]
    assert plain.count("<collision>") == plain.count("<visual>") > 0  # no visuals of its own: the collisions


@pytest.mark.parametrize("change, expected", [
    (("package://ur5e/meshes/base.stl", "package://ur5e/meshes/gone.stl"),
     "link 'base_link_inertia': mesh 'package://ur5e/meshes/gone.stl' not found .*--mesh-dir, or --collision "
     "capsules"),
    (('<sphere radius="0.05"/>', '<sphere radius="-0.05"/>'), "link 'forearm_link' collision 1: <sphere> radius "
                                                               "'-0.05': expected sizes > 0"),
    (('<sphere radius="0.05"/>', '<cone radius="0.05"/>'), "link 'forearm_link' collision 1: expected <geometry> "
                                                          "holding one of <box>"),
    (('<box size="0.06 0.09 0.12"/>', '<box size="0.06 0.09"/>'), "link 'tool0' collision 0 box size"),
])
def test_unreadable_shapes_are_refused_by_name(tmp_path, change, expected):
    folder = tmp_path / "ur5e"
    (folder / "urdf").mkdir(parents=True)
    (folder / "meshes").symlink_to(EXAMPLE.parents[1] / "meshes")
    path = folder / "urdf" / "ur5e.urdf"
    path.write_text(EXAMPLE.read_text().replace(*change))
    with pytest.raises(UserInputError, match=expected):
        family_from_urdf(path, "base", "tool0", collision="urdf")


def test_meshes_are_found_by_mesh_dir_and_need_trimesh(tmp_path, monkeypatch):
    path = tmp_path / "robot.urdf"  # not in a folder named ur5e: package://ur5e/ needs --mesh-dir
    path.write_text(EXAMPLE.read_text())
    with pytest.raises(UserInputError, match="mesh 'package://ur5e/meshes/base.stl' not found"):
        family_from_urdf(path, "base", "tool0", collision="urdf")
    notes: list[str] = []  # not asked for: the capsules, and why
    assert not family_from_urdf(path, "base", "tool0", notes=notes).shapes
    assert len(notes) == 1 and "the URDF's shapes were not read" in notes[0] and "not found" in notes[0]
    family = family_from_urdf(path, "base", "tool0", mesh_dir=EXAMPLE.parents[2])  # examples/ holds ur5e/
    assert family.shapes == family_from_urdf(EXAMPLE, "base", "tool0").shapes

    def no_trimesh(*args, **kwargs):
        raise ImportError("No module named 'trimesh'")

    monkeypatch.setattr("graphmatic_pl.kinematics.urdf.mesh_capsule", no_trimesh)
    with pytest.raises(UserInputError, match=r"needs trimesh: pip install 'graphmatic-pl\[mesh\]'"):
        family_from_urdf(EXAMPLE, "base", "tool0", collision="urdf")
    assert not family_from_urdf(EXAMPLE, "base", "tool0", collision="capsules").shapes  # no mesh read


def test_what_cannot_be_read_off_the_chain_is_not_read(tmp_path):
    """A mirrored mesh (scale -1: a left finger) and even a malformed element on a link off the chain (a finger
    beyond the tip, through a prismatic joint) do not stop the import; a flat mesh is refused by name."""
    model = EXAMPLE.read_text().replace('<link name="base"/>', """<link name="base"/>
  <link name="finger"><collision><geometry><mesh filename="../meshes/wrist3.stl" scale="1 -1 1"/></geometry>
  </collision><collision><geometry><cone/></geometry></collision></link>
  <joint name="finger_joint" type="prismatic"><parent link="tool0"/><child link="finger"/><axis xyz="0 1 0"/>
  <limit lower="0" upper="0.04" effort="1" velocity="1"/></joint>""")
    folder = tmp_path / "ur5e" / "urdf"
    folder.mkdir(parents=True)
    (folder.parent / "meshes").symlink_to(EXAMPLE.parents[1] / "meshes")
    (folder / "robot.urdf").write_text(model)
    family = family_from_urdf(folder / "robot.urdf", "base", "tool0")
    assert len(family.shapes) == 9
    # the mirrored mesh on the chain: read, mirrored (scale -1 keeps the capsule's size)
    (folder / "mirrored.urdf").write_text(EXAMPLE.read_text().replace(
        '<mesh filename="package://ur5e/meshes/wrist3.stl"/>',
        '<mesh filename="package://ur5e/meshes/wrist3.stl" scale="1 -1 1"/>'))
    mirrored = family_from_urdf(folder / "mirrored.urdf", "base", "tool0")
    assert mirrored.shapes[7].radius == pytest.approx(family.shapes[7].radius, abs=1e-12)
    import trimesh

    point = trimesh.Trimesh(vertices=[[0.1, 0.1, 0.1]] * 3, faces=[[0, 1, 2]], process=False)  # a mesh of no size
    point.export(folder.parent / "point.stl")
    (folder / "flat.urdf").write_text(EXAMPLE.read_text().replace("package://ur5e/meshes/wrist3.stl",
                                                                  "../point.stl"))
    with pytest.raises(UserInputError, match="has all its vertices at one point"):
        family_from_urdf(folder / "flat.urdf", "base", "tool0", collision="urdf")


def test_the_collision_model_is_chosen_by_scale_and_refused_where_it_cannot_hold(tmp_path, capsys):
    assert not family_from_urdf(EXAMPLE, "base", "tool0", scale=(0.8, 1.2)).shapes  # shapes fit one robot
    with pytest.raises(UserInputError, match="--collision urdf with --scale 0.8 1.2: the URDF's shapes fit"):
        family_from_urdf(EXAMPLE, "base", "tool0", scale=(0.8, 1.2), collision="urdf")
    with pytest.raises(UserInputError, match="no link from 'base_link' to 'tool0' has a <collision> element"):
        family_from_urdf(UR5_ROS, "base_link", "tool0", collision="urdf")
    out_file = tmp_path / "arm.yaml"
    code, _, out = run_main(["family", "from-urdf", str(EXAMPLE), "--base", "base", "--tip", "tool0", "--scale",
                             "0.8", "1.2", "-o", str(out_file)], capsys)
    assert code == 0 and "capsules of 0.05 m around the D-H segments (the URDF's own shapes fit the robot" in out
    code, _, out = run_main(["family", "from-urdf", str(EXAMPLE), "--base", "base", "--tip", "tool0", "-o",
                             str(out_file)], capsys)
    assert code == 0 and "collision: the URDF's 9 shapes (3 meshes as the capsules of their vertices)" in out
    assert load_family(out_file).shapes == family_from_urdf(EXAMPLE, "base", "tool0").shapes
    code, err, _ = run_main(["family", "from-urdf", str(EXAMPLE), "--base", "base", "--tip", "tool0", "--mesh-dir",
                             str(tmp_path / "nope"), "-o", str(tmp_path / "b.yaml")], capsys)
    assert code == 2 and err.strip().count("\n") == 0 and "--mesh-dir" in err
    assert not (tmp_path / "b.yaml").exists()


def test_from_urdf_names_a_pair_only_the_capsules_always_meet(tmp_path, capsys):
    """A 1 m disc, 1 cm thick, on the base: its capsule (a ball of 0.5 m) holds the upper arm's near end in every pose,
    the disc itself not; every sample would collide, and the command's line says which bodies."""
    folder = tmp_path / "ur5e" / "urdf"
    folder.mkdir(parents=True)
    (folder.parent / "meshes").symlink_to(EXAMPLE.parents[1] / "meshes")
    path = folder / "disc.urdf"
    path.write_text(EXAMPLE.read_text().replace('<link name="base_link"/>', '<link name="base_link"><collision>'
                                                '<origin xyz="0 0 0.005"/><geometry><cylinder radius="0.5" '
                                                'length="0.01"/></geometry></collision></link>'))
    code, _, out = run_main(["family", "from-urdf", str(path), "--base", "base", "--tip", "tool0", "-o",
                             str(tmp_path / "disc.yaml")], capsys)
    assert code == 0 and "the capsules of bodies 0-2 meet in every pose though their shapes do not" in out
    code, _, out = run_main(["family", "from-urdf", str(EXAMPLE), "--base", "base", "--tip", "tool0", "-o",
                             str(tmp_path / "plain.yaml")], capsys)
    assert code == 0 and "meet in every pose" not in out
