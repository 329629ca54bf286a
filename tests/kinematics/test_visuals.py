"""The robot's visuals: read per body from the example URDF (three meshes by name, a cylinder, a turned box), posed
in their D-H frames as an independent walk of the URDF's links places them, kept through the family file, written
back by ``to-urdf``; malformed ones refused by name."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from graphmatic_pl.errors import UserInputError
from graphmatic_pl.kinematics.dh import dh_frames
from graphmatic_pl.kinematics.family import Family
from graphmatic_pl.kinematics.urdf import family_from_urdf, read_urdf
from tests.conftest import fixed_family
from tests.kinematics.test_urdf_collision import _link_poses

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "ur5e" / "urdf" / "ur5e.urdf"
pytest.importorskip("trimesh")


def test_the_visuals_move_with_their_links_as_the_urdf_says():
    model = read_urdf(EXAMPLE)
    family = family_from_urdf(EXAMPLE, "base", "tool0")
    assert [(v.body, v.kind) for v in family.visuals] == [(0, "mesh"), (1, "mesh"), (2, "cylinder"), (6, "mesh"),
                                                          (6, "box")]
    assert family.visuals[0].file == "package://ur5e/meshes/base.stl" and family.visuals[3].scale == (1.0, 1.0, 1.0)
    table = family.dh_table(np.array([j.nominal_length for j in family.joints]))
    names = [j.name for j in family.joints]
    root_in_base = np.linalg.inv(_link_poses(model, {})["base"])
    for values in np.random.default_rng(1).uniform(-6, 6, (10, 6)):
        walk = _link_poses(model, dict(zip(names, values)))
        frames = (torch.from_numpy(family.base_matrix()) @ dh_frames(torch.tensor(values[None]), table))[0].numpy()
        for visual, element in zip(family.visuals, model.visuals_of(set(model.links))):
            expected = root_in_base @ walk[element.link] @ element.origin
            assert np.abs(frames[visual.body] @ visual.matrix() - expected).max() < 1e-9


def test_scaled_families_keep_no_visuals():
    notes: list[str] = []
    assert not family_from_urdf(EXAMPLE, "base", "tool0", scale=(0.9, 1.1), notes=notes).visuals
    assert any("visuals fit the robot itself" in note for note in notes)


@pytest.mark.parametrize("visual, expected", [
    ([{"body": 1, "shape": "mesh"}], r"visual\[0\]: expected the keys body, shape, file"),
    ([{"body": 1, "shape": "mesh", "file": "a.stl", "scale": [1, 0, 1]}], r"visual\[0\].scale: expected factors"),
    ([{"body": 9, "shape": "mesh", "file": "a.stl"}], r"visual\[0\].body: expected a body"),
    ([{"body": 1, "shape": "sphere", "radius": -1}], r"visual\[0\].radius: expected sizes > 0"),
    ([{"body": 1, "shape": "cone"}], r"visual\[0\].shape: expected one of box, cylinder, sphere, capsule, mesh"),
])
def test_malformed_visuals_are_refused_by_name(visual, expected):
    with pytest.raises(UserInputError, match=expected):
        Family.from_dict(fixed_family(visual=visual))


def test_visuals_stay_out_of_the_digest_and_survive_the_manifest():
    raw = fixed_family(visual=[{"body": 2, "shape": "mesh", "file": "package://x/y.dae", "scale": [1, -1, 1],
                                "xyz": [0.1, 0, 0], "rpy": [0, 1.0, 0]}])
    family = Family.from_dict(raw)
    assert Family.from_dict(family.to_dict()).visuals == family.visuals
    assert family.digest() == Family.from_dict(fixed_family()).digest()
