"""``python -m graphmatic_pl family``: list, show, from-urdf, to-urdf, end to end on files, and bad input."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from graphmatic_pl.kinematics import load_family
from graphmatic_pl.kinematics.urdf import read_urdf, robot_frames
from tests.conftest import run_main

UR5_ROS = Path(__file__).parent / "robots" / "ur5_ros.urdf"


def test_list_and_show(capsys):
    code, _, out = run_main(["family", "list"], capsys)
    assert code == 0 and "ur5: 6 joints, length sampling 'scale'" in out and "dof3: 3 joints" in out
    code, _, out = run_main(["family", "show", "panda"], capsys)
    assert code == 0 and "panda: 7 revolute joints" in out and "tool: xyz [0.0, 0.0, 0.107]" in out
    assert "tool position at theta = 0 (nominal lengths): [0.088, 0.0, 0.926] m" in out


def test_from_urdf_writes_a_family_that_loads(tmp_path, capsys):
    out_file = tmp_path / "arm.yaml"
    code, _, out = run_main(["family", "from-urdf", str(UR5_ROS), "--base", "base_link", "--tip", "tool0",
                             "--scale", "0.9", "1.1", "--name", "my_ur5", "-o", str(out_file)], capsys)
    assert code == 0 and "6 joints from 'base_link' to 'tool0'" in out
    family = load_family(out_file)
    assert family.name == "my_ur5" and family.length_sampling == "scale"
    assert all(j.scale == (0.9, 1.1) for j in family.joints)
    # the file as written is the family that matches the URDF
    walk = read_urdf(UR5_ROS).chain("base_link", "tool0")
    q = torch.rand(50, 6, dtype=torch.float64) * 6 - 3
    table = family.dh_table(np.array([j.nominal_length for j in family.joints]))
    assert (robot_frames(family, table, q)[:, -1] - walk.forward(q)).abs().max() < 1e-9
    assert [p.name for p in tmp_path.iterdir()] == ["arm.yaml"]


def test_to_urdf_of_a_family_and_of_a_dataset(tmp_path, capsys):
    code, _, _ = run_main(["generate", "--family", "ur5", "--root", str(tmp_path / "data"), "--samples-per-config",
                           "30", "--configs", "3", "--validation-samples", "20", "--validation-configs", "2",
                           "--quiet"], capsys)
    assert code == 0
    folder = next((tmp_path / "data").iterdir())
    manifest = json.loads((folder / "manifest.json").read_text())
    conf = manifest["configurations"][1]
    # the manifest's link lengths are what the graphs read from its D-H rows: hypot(a_i, d_i) for a robot's rows
    assert conf["link_lengths"] == np.hypot(conf["dh"]["a"], conf["dh"]["d"]).tolist()
    urdf = tmp_path / "ur5_1.urdf"
    code, _, out = run_main(["family", "to-urdf", str(folder), "--config-id", "1", "-o", str(urdf)], capsys)
    assert code == 0 and "ur5_1, 6 joints" in out
    chain = read_urdf(urdf).chain("base_link", "tool0")
    ur5 = load_family("ur5")
    table = ur5.dh_table(np.array(conf["link_lengths"]))
    q = torch.rand(50, 6, dtype=torch.float64) * 6 - 3
    assert (chain.forward(q) - robot_frames(ur5, table, q)[:, -1]).abs().max() < 1e-12
    # configuration 1 drawn from the family file as generate draws it: the same arm
    again = tmp_path / "again.urdf"
    code, _, _ = run_main(["family", "to-urdf", "ur5", "--config-id", "1", "--configs", "3",
                           "--validation-configs", "2", "-o", str(again)], capsys)
    assert code == 0
    assert (read_urdf(again).chain("base_link", "tool0").forward(q) - chain.forward(q)).abs().max() < 1e-12
    code, _, _ = run_main(["family", "to-urdf", "panda", "-o", str(tmp_path / "panda.urdf")], capsys)
    assert code == 0 and 'robot name="panda_nominal"' in (tmp_path / "panda.urdf").read_text()


@pytest.mark.parametrize("args, expected", [
    (["from-urdf", "MISSING", "--base", "a", "--tip", "b"], "does not exist"),
    (["from-urdf", "NOTXML", "--base", "a", "--tip", "b"], "is not XML"),
    (["from-urdf", "UR5", "--base", "base_link", "--tip", "nope"], "--tip link 'nope' does not exist"),
    (["from-urdf", "UR5", "--base", "wrist_3_link", "--tip", "shoulder_link"], "not below base link"),
    (["from-urdf", "UR5", "--base", "tool0", "--tip", "finger_right"], "is a mimic joint"),
    (["from-urdf", "UR5", "--base", "base_link", "--tip", "tool0", "--scale", "-1", "1"], "never crosses 0"),
    (["from-urdf", "UR5", "--base", "base_link", "--tip", "tool0", "--link-radius", "0"], "--link-radius"),
    (["to-urdf", "nofamily"], "unknown family 'nofamily'"),
    (["to-urdf", "dof3", "--config-id", "42"], "--config-id 42: expected one of"),
    (["to-urdf", "FOLDER"], "without manifest.json"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys, args, expected):
    (tmp_path / "not.urdf").write_text("<robot")
    (tmp_path / "folder").mkdir()
    names = {"MISSING": str(tmp_path / "missing.urdf"), "NOTXML": str(tmp_path / "not.urdf"), "UR5": str(UR5_ROS),
             "FOLDER": str(tmp_path / "folder")}
    out_file = tmp_path / "out.file"
    code, err, _ = run_main(["family", *[names.get(a, a) for a in args], "-o", str(out_file)], capsys)
    assert code == 2 and expected in err and err.startswith("error: ")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder", "not.urdf"]


def test_an_output_in_a_missing_folder_is_refused(tmp_path, capsys):
    code, err, _ = run_main(["family", "to-urdf", "ur5", "-o", str(tmp_path / "no" / "ur5.urdf")], capsys)
    assert code == 2 and "does not exist" in err
