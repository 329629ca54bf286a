"""The committed distillation of messages linear in the lengths (``docs/symbolic/runs/m3-linear``, docs/symbolic.md
"Messages linear in the lengths"): its composed expressions are dof3's IK, judged on arms and poses built here by
the hand-written forward kinematics of ``tests/closed_form.py``, far outside the training lengths too."""

import json
from pathlib import Path

import numpy as np
import pytest

from graphmatic_pl.kinematics import load_family
from tests.closed_form import dof3_ik, dof3_pose

sympy = pytest.importorskip("sympy")

RUNS = Path(__file__).resolve().parents[2] / "docs" / "symbolic" / "runs"


def _samples(scale: float, seed: int, count: int = 400):
    """Poses of arms of dof3's lengths times ``scale`` (each length drawn on its own), by name, with their angles."""
    family = load_family("dof3")
    rng = np.random.default_rng(seed)
    lo = np.array([j.theta_range[0] for j in family.joints])
    hi = np.array([j.theta_range[1] for j in family.joints])
    theta = lo + (hi - lo) * rng.random((count, 3))
    lengths = scale * rng.uniform([0.4, 0.3, 0.2], [0.6, 0.45, 0.35], size=(count, 3))
    position, rotation = dof3_pose(theta, *lengths.T)
    values = {"x": position[:, 0], "y": position[:, 1], "z": position[:, 2]}
    values.update({f"r{i + 1}{k + 1}": rotation[:, i, k] for i in range(3) for k in range(3)})
    values.update({f"U_{k + 1}": lengths[:, k] for k in range(3)})
    return values, theta, (position, rotation, lengths)


@pytest.mark.slow
@pytest.mark.parametrize("run", ["m3-linear", "m3-linear-seed1"])  # two training seeds of the same config
def test_the_composed_expressions_are_dof3s_ik_on_arms_inside_and_far_outside_the_training_lengths(run):
    from graphmatic_pl.symbolic import exact

    distilled = json.loads((RUNS / run / "distilled" / "distilled.json").read_text())
    assert distilled["options"]["node_target"] == "truth"
    assert all(o["exact_fit"] for node in distilled["nodes"] for o in node["outputs"])
    family = load_family("dof3")
    splits = {"inside": _samples(1.0, 0), "doubled": _samples(2.0, 1), "halved": _samples(0.5, 2)}
    samples = {split: (values, theta) for split, (values, theta, _) in splits.items()}
    for split, (_, theta, (position, rotation, lengths)) in splits.items():
        # the hand-written closed form agrees with the angles that made the poses (the judge is sound)
        closed = dof3_ik(position, rotation, *lengths.T)
        assert np.abs(exact.wrap(closed - theta)).max() < 1e-9, split
    for j in range(3):
        entry = distilled["ik"][f"theta_{j + 1}"]
        s, c = (sympy.sympify(entry[k]) for k in ("sin", "cos"))
        s, c = (e.xreplace({v: sympy.Symbol(str(v), real=True) for v in e.free_symbols}) for e in (s, c))
        for split, (values, theta) in samples.items():
            # as composed (constants to 6 significant digits): within 1e-4 rad on every arm
            assert exact.angle_errors(s, c, values, theta[:, j]).max() < 1e-4, (j, split)
        result = exact.recovery(s, c, j + 1, family, samples)
        assert result["exact"] and result["inverts_fk"], (j, result["expression"])
        assert all(result[f"max_error_{split}"] < 1e-9 for split in samples), result
        assert result["complexity"] <= 34  # as judged: the sides' shared 1 / U_2 dropped (docs/symbolic.md)


@pytest.mark.slow
def test_the_six_joint_runs_messages_are_exact_lines_in_the_lengths_and_its_joint_laws_are_not_claimed():
    """The committed graph route on the 6R one-branch wrist (docs/symbolic.md, "A spherical wrist on one IK branch"):
    every phi_e formula a line in its two ends' lengths, fitted to round-off on the fit and validation rows; no phi_v
    formula claimed exact, and its composed rows in the benchmark JSON not exact either."""
    distilled = json.loads((RUNS / "irb120-m6-linear" / "distilled" / "distilled.json").read_text())
    assert distilled["options"]["node_target"] == "truth" and len(distilled["edges"]) == 30
    for edge in distilled["edges"]:
        # the lengths of the edge's two ends (U5, the IRB 120's zero length, is constant and dropped)
        ends = sorted({sympy.Symbol(f"U{edge[k]}", real=True) for k in ("sender", "receiver")}, key=str)
        assert len(edge["components"]) == 6
        for component in edge["components"]:
            assert component["exact_fit"], component["expression"]
            expr = sympy.sympify(component["expression"], locals={str(u): u for u in ends})
            assert expr.free_symbols <= set(ends) and sympy.Poly(expr, *ends).total_degree() <= 1, expr
    assert not any(o["exact_fit"] for node in distilled["nodes"] for o in node["outputs"])
    rows = json.loads((RUNS.parents[1] / "benchmarks" / "symbolic-ik-gnn-irb120.json").read_text())["rows"]
    assert [r["joint"] for r in rows] == [1, 2, 3, 4, 5, 6] and not any(r["exact"] for r in rows)
