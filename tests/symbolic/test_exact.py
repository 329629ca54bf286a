"""Exact symbolic IK (issue 23): the dof3 closed form by hand, the recovery check that accepts it and refuses wrong
formulas, the library's numerics at float32 precision, and the composition of a distilled layer against the layer."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from graphmatic_pl.data.features import edge_template, graph_batch
from graphmatic_pl.data.storage import read_manifest
from graphmatic_pl.kinematics.family import load_family
from graphmatic_pl.kinematics.jacobian import dh_pose
from graphmatic_pl.symbolic.record import edge_feature_names, node_feature_names
from tests.closed_form import dof3_ik, dof3_pose

sp = pytest.importorskip("sympy")

from graphmatic_pl.symbolic import exact  # noqa: E402  (needs sympy)

NAMES = ["x", "y", "z", *[f"r{i}{j}" for i in range(1, 4) for j in range(1, 4)], "U_1", "U_2", "U_3"]
S = {n: sp.Symbol(n, real=True) for n in NAMES}

#: The dof3 closed form (tests/closed_form.dof3_ik) as (sin theta_j, cos theta_j) in the rotation matrix's entries:
#: c1 = -r23, s1 = r13, (c23, s23) = (r32, r31), reach r = c1 x + s1 y, h = z - U_1.
_REACH = -S["r23"] * S["x"] + S["r13"] * S["y"]
_HEIGHT = S["z"] - S["U_1"]
CLOSED_FORM = {
    1: (S["r13"], -S["r23"]),
    2: ((-_REACH + S["U_3"] * S["r32"]) / S["U_2"], (_HEIGHT - S["U_3"] * S["r31"]) / S["U_2"]),
    3: ((S["r31"] * _REACH - S["r32"] * _HEIGHT) / S["U_2"],
        (S["r32"] * _REACH + S["r31"] * _HEIGHT - S["U_3"]) / S["U_2"]),
}


def split_lengths(folder):
    """Link lengths (C, 3) of every split's arms of a dataset, and arms twice outside the training ones."""
    configurations = read_manifest(folder)["configurations"]
    arms = {role: np.array([c["link_lengths"] for c in configurations if c["role"] == role])
            for role in ("train", "validation", "extrapolation")}
    arms["outside"] = np.concatenate([2 * arms["train"], 0.5 * arms["train"]])
    return arms


def samples(lengths, per_config=200, seed=0):
    """Joint angles on every arm, their float64 pose by the package's FK and by hand, and the named values."""
    family = load_family("dof3")
    rng = np.random.default_rng(seed)
    u = np.repeat(lengths, per_config, axis=0)
    theta = rng.uniform(-math.pi, math.pi, (len(u), 3))
    tables = [family.dh_table(row) for row in u]
    dh = {k: torch.as_tensor(np.stack([getattr(t, k) for t in tables])) for k in ("a", "d", "alpha", "theta_off")}
    position, rotation = (t.numpy() for t in dh_pose(torch.as_tensor(theta), **dh))
    values = {"x": position[:, 0], "y": position[:, 1], "z": position[:, 2]}
    values.update({f"r{i + 1}{j + 1}": rotation[:, i, j] for i in range(3) for j in range(3)})
    values.update({f"U_{k + 1}": u[:, k] for k in range(3)})
    return theta, position, rotation, u, values


def test_the_dof3_closed_form_inverts_fk_on_every_split(family_datasets):
    for split, lengths in split_lengths(family_datasets["dof3"]).items():
        theta, position, rotation, u, _ = samples(lengths)
        hand_position = np.empty_like(position)
        hand_rotation = np.empty_like(rotation)
        for k in range(len(theta)):
            p, r = dof3_pose(theta[k:k + 1], *u[k])
            hand_position[k], hand_rotation[k] = p[0], r[0]
        # the package's FK is the arm's (tests/closed_form.py derives it apart), and the closed form inverts it
        np.testing.assert_allclose(position, hand_position, atol=1e-12)
        np.testing.assert_allclose(rotation, hand_rotation, atol=1e-12)
        solved = dof3_ik(position, rotation, u[:, 0], u[:, 1], u[:, 2])
        assert np.abs(exact.wrap(solved - theta)).max() < 1e-12, split
        again, _ = dof3_pose(solved[:1], *u[0])
        np.testing.assert_allclose(again[0], position[0], atol=1e-12)


def test_recovery_accepts_the_closed_form_and_refuses_wrong_formulas(family_datasets):
    family = load_family("dof3")
    fk = exact.symbolic_fk(family)
    arms = split_lengths(family_datasets["dof3"])
    split_samples = {}
    for split, lengths in arms.items():
        theta, *_, values = samples(lengths, per_config=50)
        split_samples[split] = (values, theta)
    for joint, (s, c) in CLOSED_FORM.items():
        result = exact.recovery(s, c, joint, family, split_samples, fk=fk)
        assert result["exact"] and result["inverts_fk"], (joint, result)
        assert max(v for k, v in result.items() if k.startswith("max_error_")) < 1e-9
    # a regressor's constants: 0.9998 and 1e-4 round to 1 and 0 (3 decimals) and the law is recovered
    noisy = (0.9998 * S["r13"] + 1e-4 * S["x"], -1.0003 * S["r23"])
    assert exact.recovery(*noisy, 1, family, split_samples, fk=fk)["exact"]
    # deliberately wrong: U_2 and U_3 swapped in theta_2 (every split off by far more than 1e-6, and not FK's inverse)
    s, c = CLOSED_FORM[2]
    swapped = {S["U_2"]: S["U_3"], S["U_3"]: S["U_2"]}
    wrong = exact.recovery(s.xreplace(swapped), c.xreplace(swapped), 2, family, split_samples, fk=fk)
    assert not wrong["exact"] and not wrong["inverts_fk"] and wrong["max_error_train"] > 1e-2
    # sympy's verdict alone (recovery asks it only where no sample contradicts the identity)
    assert not exact.inverts_fk(s.xreplace(swapped), c.xreplace(swapped), 2, family, fk)
    assert exact.inverts_fk(s, c, 2, family, fk)
    # the half-turn: (-sin, -cos) passes the symbolic identity but not the angles
    flipped = exact.recovery(-s, -c, 2, family, split_samples, fk=fk)
    assert flipped["inverts_fk"] and not flipped["exact"] and flipped["max_error_validation"] > 3.0
    # a formula right on the training arms only (a constant for U_1): exact nowhere
    fixed = exact.recovery(s, c.xreplace({S["U_1"]: sp.Float(float(arms["train"][:, 0].mean()))}), 2, family,
                           split_samples, fk=fk)
    assert not fixed["inverts_fk"] and not fixed["exact"]


def test_library_features_constant_at_float32_precision_are_never_used():
    from graphmatic_pl.symbolic.regress import evaluate, library_path

    rng = np.random.default_rng(0)
    pz = rng.normal(size=400)
    roll64 = rng.choice([-math.pi / 2, math.pi / 2], size=400)  # dof3's roll: +-pi/2 exactly
    roll32 = roll64.astype(np.float32).astype(np.float64)  # as a float32 model records it: cos = -4.4e-8
    y = 1.78 * pz * np.sin(roll32) + 0.3 * pz + 1e-3 * rng.normal(size=400)
    names = ["fb_pz", "roll"]
    formulas = library_path(np.c_[pz, roll32], y, names, steps=6)
    assert formulas
    for text in formulas:
        assert "cos(roll)" not in text, text
        on64 = evaluate(text, names, np.c_[pz, roll64])
        on32 = evaluate(text, names, np.c_[pz, roll32])
        np.testing.assert_allclose(on64, on32, atol=1e-6)  # the formula means the same at either precision


def _hand_distilled():
    """A DE sincos distillation of a 3-joint full graph (matrix orientation) written by hand."""
    template = edge_template(3, "full")
    names = {"mode": "de", "orientation": "matrix", "feedback": False}
    edge_names = [node_feature_names(s, **names) + node_feature_names(r, **names) + edge_feature_names(s, r, "pair")
                  for s, r in template.t().tolist()]
    node_names = [node_feature_names(j, **names) + ["m1", "m2"] for j in range(3)]
    edges = []
    for s, r in template.t().tolist():
        m1 = f"U{s + 1}*cos(alpha{s + 1}) + 0.5*U{r + 1}*x"
        m2 = f"U{s + 1}*sin(theta_off{s + 1} + 0.3) - r13*U{r + 1}"
        edges.append({"sender": s + 1, "receiver": r + 1, "components": [{"expression": m1}, {"expression": m2}]})
    nodes = [{"joint": j + 1, "outputs": [{"expression": f"m1*r11 + m2 - {j}*z"},
                                          {"expression": f"m2**2 + r23*m1 + theta_off{j + 1}"}]} for j in range(3)]
    family = load_family("dof3")
    constants = {}
    for k, joint in enumerate(family.joints):
        constants[f"theta_off{k + 1}"] = joint.theta_off
        constants[f"alpha{k + 1}"] = joint.alpha
    return {"format": 2, "settings": {"mode": "de", "orientation": "matrix", "connectivity": "full",
                                      "edge_features": "pair", "feedback": False},
            "target": "sincos", "template": template.tolist(), "edge_names": edge_names, "node_names": node_names,
            "edges": edges, "nodes": nodes, "constants": constants}


def test_the_composition_is_the_layer_on_random_graphs():
    from graphmatic_pl.symbolic.distill import symbolic_conv

    distilled = _hand_distilled()
    family = load_family("dof3")
    rng = np.random.default_rng(3)
    count = 64
    lengths = np.stack([family.sample_link_lengths(rng) for _ in range(count)])
    tables = [family.dh_table(u) for u in lengths]
    dh = {k: torch.as_tensor(np.stack([getattr(t, k) for t in tables])) for k in ("a", "d", "alpha", "theta_off")}
    theta = torch.as_tensor(rng.uniform(-math.pi, math.pi, (count, 3)))
    position, rotation = dh_pose(theta, **dh)
    transform = torch.eye(4, dtype=torch.float64).repeat(count, 1, 1)
    transform[:, :3, :3], transform[:, :3, 3] = rotation, position
    from graphmatic_pl.kinematics.pose import pose_from_matrix

    batch = graph_batch(dh, pose_from_matrix(transform).float(), length=family, mode="de", connectivity="full",
                        edge_features="pair", orientation="matrix")
    x = batch.x.reshape(count, 3, -1)
    edge_attr = batch.edge_attr.reshape(count, 6, -1)
    layer = symbolic_conv(distilled).forward_uniform(x.double(), edge_attr.double(), batch.edge_template)
    ik = exact.compose(distilled, digits=None)
    assert set(ik) == {"theta_1", "theta_2", "theta_3"} and all("latex" in e for e in ik.values())
    values = {name: x[:, 0, k].double().numpy() for k, name in enumerate(node_feature_names(0, mode="de",
                                                                                            orientation="matrix",
                                                                                            feedback=False))}
    receivers = batch.edge_template[1].tolist()
    # the graphs' own (float32) lengths: the receiver's U of an edge into each joint
    values.update({f"U_{k + 1}": edge_attr[:, receivers.index(k), 3].double().numpy() for k in range(3)})
    np.testing.assert_allclose(values["U_2"], lengths[:, 1], rtol=1e-6)
    for j in range(3):
        for c, key in enumerate(("sin", "cos")):
            expr = sp.sympify(ik[f"theta_{j + 1}"][key])
            symbols = sorted(expr.free_symbols, key=str)
            assert {str(s) for s in symbols} <= set(values), expr  # the graph's named inputs only
            got = sp.lambdify(symbols, expr, "numpy")(*[values[str(s)] for s in symbols])
            # the layer sees alpha and theta_off as float32 (cos(float32(pi / 2)) = -4.4e-8), the composition the
            # table's exact multiples of 15 degrees: they agree to float32 round-off
            np.testing.assert_allclose(got, layer[:, j, c].numpy(), rtol=1e-6, atol=1e-6)
    # the composed layer of test --distilled gives the same outputs
    composed = exact.ComposedConv(ik, node_feature_names(0, mode="de", orientation="matrix", feedback=False),
                                  length_column=3, target="sincos", template=batch.edge_template)
    np.testing.assert_allclose(composed.forward_uniform(x.double(), edge_attr.double(), batch.edge_template).numpy(),
                               layer.numpy(), rtol=1e-6, atol=1e-6)
    # with float32 inputs the layer agrees with float64 to float32 round-off
    on32 = symbolic_conv(distilled).forward_uniform(x, edge_attr, batch.edge_template).double()
    np.testing.assert_allclose(on32.numpy(), layer.numpy(), rtol=1e-5, atol=1e-5)


def test_compose_refuses_what_is_no_ik():
    distilled = _hand_distilled()
    with pytest.raises(ValueError, match="only a DE layer"):
        exact.compose({**distilled, "settings": {**distilled["settings"], "mode": "rg"}})
    with pytest.raises(ValueError, match="no constants"):
        exact.compose({k: v for k, v in distilled.items() if k != "constants"})
    json.dumps(exact.compose(distilled))  # what distilled.json stores is text


def test_constants_are_made_exact_as_the_tables_angles_put_them():
    x = sp.Symbol("x", real=True)
    assert exact.rational_constants(0.99987 * x) == x
    assert exact.rational_constants(0.86603 * x) == sp.sqrt(3) / 2 * x  # cos 30 deg
    assert exact.rational_constants(0.337 * x) == sp.Rational(337, 1000) * x  # no nicer number: rounded
    assert exact.rational_constants(1e-4 * x + 2.0004) == 2


def test_the_judged_form_drops_only_a_positive_factor_both_sides_share():
    x, y, r13, u2 = S["x"], S["y"], S["r13"], S["U_2"]
    # a length both denominators share: atan2(a / U_2, b / U_2) = atan2(a, b), U_2 > 0
    assert exact.rounded_sides(x / u2, (y - 1) / u2) == (x, y - 1)
    # shared in part: the rotation entry stays where it was
    s, c = exact.rounded_sides(x / (u2 * r13), y / u2)
    assert (sp.simplify(s - x / r13), sp.simplify(c - y)) == (0, 0)
    # a factor of unknown sign is kept: atan2(x / r13, y / r13) is atan2(x, y) turned by pi where r13 < 0
    assert exact.rounded_sides(x / r13, y / r13) == (x / r13, y / r13)
    # nor is a negative length factor taken for a positive one
    assert exact.rounded_sides(x / (u2 - 1), y / (u2 - 1)) == (x / (u2 - 1), y / (u2 - 1))
    # a positive number both numerators share (a 45 deg offset's sqrt(2)/2), but not a symbol (it may vanish)
    assert exact.rounded_sides(sp.sqrt(2) / 2 * x, sp.sqrt(2) / 2 * (y - x)) == (x, y - x)
    assert exact.rounded_sides(2 * x + 2 * y, 2 * y) == (x + y, y)  # an integer, not counted twice
    assert exact.rounded_sides(3 * x + 3, 6 * y) == (x + 1, 2 * y)
    assert exact.rounded_sides(1.001 * r13, -1.001 * x) == (r13, -x)  # a fitted constant, rounded to 1001/1000
    assert exact.rounded_sides(u2 * x, u2 * y) == (u2 * x, u2 * y)
    # the judged form is the same angle: on samples with every sign of r13
    rng = np.random.default_rng(0)
    values = {"x": rng.normal(size=50), "y": rng.normal(size=50), "r13": rng.normal(size=50),
              "U_2": rng.uniform(0.1, 2.0, 50)}
    theta = np.arctan2(values["x"] / (values["U_2"] * values["r13"]), values["y"] / values["U_2"])
    s, c = exact.rounded_sides(x / (u2 * r13), y / u2)
    assert exact.angle_errors(s, c, values, theta).max() < 1e-12


def _symbolic_ik_module():
    """benchmarks/symbolic_ik.py (not a package: imported from its folder)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
    import symbolic_ik

    return symbolic_ik


@pytest.mark.slow
def test_rescore_judges_a_graph_rows_composed_expressions_again(tmp_path, monkeypatch):
    """benchmarks/symbolic_ik.py rescore on the committed second-seed rows: a graph row is judged again from its
    distilled.json's expressions on the samples `composed` drew (its model's data), whatever the row held."""
    root = Path(__file__).resolve().parents[2]
    committed = json.loads((root / "docs" / "benchmarks" / "symbolic-ik-gnn-linear-seed1.json").read_text())
    stale = json.loads(json.dumps(committed))
    for row in stale["rows"]:
        row.update(exact=False, inverts_fk=False, complexity=0, max_error_outside=1.0)
    path = tmp_path / "rows.json"
    path.write_text(json.dumps(stale))
    monkeypatch.chdir(root)  # the rows name their distillations relative to the repository
    _symbolic_ik_module().rescore([str(path)])
    again = json.loads(path.read_text())
    for old, new in zip(committed["rows"], again["rows"]):
        assert new["exact"] and new["inverts_fk"] and new["complexity"] == old["complexity"], new["expression"]
        assert new["max_error_outside"] == pytest.approx(old["max_error_outside"], abs=1e-12)
    # the samples of another seed: recorded by `composed` now; a JSON from before held it in its command only
    import argparse

    module = _symbolic_ik_module()
    drawn = module.composed(argparse.Namespace(distilled=[committed["rows"][0]["distilled"]], label=["s5"],
                                               per_config=40, seed=5))
    assert drawn["seed"] == 5
    older = json.loads(json.dumps({k: v for k, v in drawn.items() if k != "seed"}))
    older["command"] = "benchmarks/symbolic_ik.py composed ... --seed 5 --per-config 40"
    for row in older["rows"]:
        row["max_error_unrounded_train"] = 1.0
    path.write_text(json.dumps(older))
    module.rescore([str(path)])
    for old, new in zip(drawn["rows"], json.loads(path.read_text())["rows"]):
        assert new["max_error_unrounded_train"] == old["max_error_unrounded_train"]  # the same samples again


@pytest.mark.slow
@pytest.mark.skipif(__import__("importlib").util.find_spec("pyoperon") is None, reason="needs the symbolic extra")
def test_direct_regression_recovers_the_base_joint_exactly(family_datasets):
    """benchmarks/symbolic_ik.py's setup in small: Operon (constant optimisation on) from the node inputs to
    (sin theta_1, cos theta_1), the simplest exact fit of each front, judged by the recovery check."""
    from graphmatic_pl.symbolic import expressions
    from graphmatic_pl.symbolic.regress import pareto_front

    symbolic_ik = _symbolic_ik_module()
    family = load_family("dof3")
    arms = split_lengths(family_datasets["dof3"])
    values, theta = symbolic_ik.arm_samples(family, arms["train"], 100, np.random.default_rng(0))
    names = [n for n in NAMES if np.ptp(values[n]) > 1e-9]
    X = np.stack([values[n] for n in names], axis=1)
    picked = [symbolic_ik._pick(pareto_front(X, f(theta[:, 0]), names, time_limit=2,
                                             symbols=symbolic_ik.DIRECT_SYMBOLS)) for f in (np.sin, np.cos)]
    s, c = (expressions.parse(p.text, names) for p in picked)
    held = {split: symbolic_ik.arm_samples(family, lengths, 20, np.random.default_rng(1))
            for split, lengths in arms.items()}
    result = exact.recovery(s, c, 1, family, held)
    assert result["exact"], result


def test_the_symbolic_teacher_config_is_what_the_docs_distil():
    from tests.conftest import resolved_config

    config = resolved_config("ours-symbolic-3")
    data, model = config["data"], config["model"]
    assert (data["family"], data["mode"], data["connectivity"], data["orientation"]) == ("dof3", "de", "full",
                                                                                         "matrix")
    assert (model["target"], model["message_size"], model["message_pose"]) == ("sincos", 3, False)
    assert model["angle_loss"] > 0 and model["pose_loss"] > 0
    # the teacher under 1 cm: the same design, phi_e seeing the pose, as the row m3-pose-500k-e60 was trained
    accurate = resolved_config("ours-symbolic-3-pose")
    for section in ("data", "model"):
        changed = {k for k in config[section] if accurate[section][k] != config[section][k]}
        assert changed == {"data": {"samples_per_config", "batch_size"}, "model": {"message_pose"}}[section], changed
    assert accurate["model"]["message_pose"] and accurate["data"]["samples_per_config"] == 500_000
    assert accurate["trainer"]["max_epochs"] == accurate["model"]["schedule_epochs"] == 60


def test_a_shared_formula_reads_each_edge_in_its_own_names_and_hop():
    from graphmatic_pl.symbolic.distill import _constants, _generic_edge_names, _specific
    from graphmatic_pl.symbolic.record import Records

    template = edge_template(3, "full")
    settings = {"mode": "de", "orientation": "matrix", "feedback": False}
    node_names = [node_feature_names(j, **settings) for j in range(3)]
    width = len(node_names[0])
    edge_names = [node_names[s] + node_names[r] + edge_feature_names(s, r, "sender_hop")
                  for s, r in template.t().tolist()]
    generic = [_generic_edge_names(n, s, r, width) for n, (s, r) in zip(edge_names, template.t().tolist())]
    assert all(g == generic[0] for g in generic)
    assert {"alpha_s", "U_s", "hop", "theta_off_s", "theta_off_r"} <= set(generic[0])
    for k, (s, r) in enumerate(template.t().tolist()):
        got = sp.sympify(_specific("U_s*hop + theta_off_r - x", generic[k], edge_names[k]))
        assert sp.simplify(got - sp.sympify(f"U{s + 1}*hop + theta_off{r + 1} - x")) == 0
    # recorded graphs: theta_off fixed per joint, alpha and U per joint, hop = receiver - sender per edge type
    rng = np.random.default_rng(0)
    graphs = 20
    x = torch.as_tensor(rng.normal(size=(graphs, 3, width)))
    x[:, :, -1] = torch.tensor([0.0, math.pi / 2, 0.0])
    lengths = torch.as_tensor(rng.uniform(0.2, 0.5, size=(graphs, 3)))
    alpha = torch.tensor([math.pi / 2, 0.0, 0.0])
    sender, receiver = template
    edge_attr = torch.stack([alpha[sender].expand(graphs, -1), lengths[:, sender],
                             (receiver - sender).double().expand(graphs, -1)], dim=-1)
    edge_inputs = torch.cat([x[:, sender], x[:, receiver], edge_attr], dim=-1)
    node_inputs = torch.cat([x, torch.zeros(graphs, 3, 1, dtype=torch.float64)], dim=-1)
    records = Records(edge_inputs, torch.zeros(graphs, 6, 1), node_inputs, torch.zeros(graphs, 3, 2), template,
                      edge_names, [n + ["m1"] for n in node_names])
    constants, edge_constants = _constants(records)
    assert constants["theta_off2"] == pytest.approx(math.pi / 2) and constants["alpha1"] == pytest.approx(math.pi / 2)
    assert "hop" not in constants and "U1" not in constants
    assert [e["hop"] for e in edge_constants] == [float(r - s) for s, r in template.t().tolist()]
    # composed: joint 2 hears U_1 at hop +1 and U_3 at hop -1
    distilled = {**_hand_distilled(), "constants": constants, "edge_constants": edge_constants,
                 "edge_names": edge_names,
                 "node_names": [n + ["m1"] for n in node_names],
                 "edges": [{"components": [{"expression": _specific("U_s*hop", generic[k], edge_names[k])}]}
                           for k in range(6)],
                 "nodes": [{"outputs": [{"expression": "m1"}, {"expression": "1"}]} for _ in range(3)]}
    ik = exact.compose(distilled, digits=None)
    assert sp.simplify(sp.sympify(ik["theta_2"]["sin"]) - sp.sympify("U_1 - U_3")) == 0


def test_the_composed_layer_refuses_graphs_of_another_design():
    from graphmatic_pl.errors import UserInputError

    ik = exact.compose(_hand_distilled())
    names = node_feature_names(0, mode="de", orientation="matrix", feedback=False)
    composed = exact.ComposedConv(ik, names, length_column=3, target="sincos", template=edge_template(3, "full"))
    with pytest.raises(UserInputError, match="--composed: graphs of 3 nodes"):
        composed.forward_uniform(torch.zeros(2, 3, len(names)), torch.zeros(2, 4, 4), edge_template(3, "neighbour"))


# --- a spherical wrist on one IK branch (benchmarks/families/irb120-one-branch.yaml) ----------------------------
ONE_BRANCH = "benchmarks/families/irb120-one-branch.yaml"


def test_the_one_branch_wrists_base_joint_is_the_wrist_centres_azimuth():
    """Within the narrowed ranges the wrist centre (the flange less U_6 along the approach axis, R's third column)
    is ahead of axis 1, so theta_1 = atan2(y - U_6 r23, x - U_6 r13) on every arm, inside and outside the training
    lengths: the law the direct regression's theta_1 must equal (docs/symbolic.md)."""
    family = load_family(ONE_BRANCH)
    rng = np.random.default_rng(0)
    lengths = np.stack([family.sample_link_lengths(rng) for _ in range(4)])
    module = _symbolic_ik_module()

    def azimuth_error(values, theta):  # the largest wrapped gap between the wrist centre's azimuth and theta_1
        azimuth = np.arctan2(values["y"] - values["U_6"] * values["r23"], values["x"] - values["U_6"] * values["r13"])
        return np.abs(np.angle(np.exp(1j * (azimuth - theta[:, 0])))).max()

    for arms in (lengths, 2 * lengths, 0.5 * lengths):
        assert azimuth_error(*module.arm_samples(family, arms, 200, rng)) < 1e-12
    # the recovery check (the judge of benchmarks/symbolic_ik.py direct) accepts the law, sympy inverting the
    # 6-joint FK, and refuses its mirror image
    held = {"train": module.arm_samples(family, lengths, 50, rng),
            "outside": module.arm_samples(family, 2 * lengths, 50, rng)}
    wx, wy = S["x"] - sp.Symbol("U_6", real=True) * S["r13"], S["y"] - sp.Symbol("U_6", real=True) * S["r23"]
    norm = sp.sqrt(wx ** 2 + wy ** 2)
    assert exact.recovery(wy / norm, wx / norm, 1, family, held)["exact"]
    assert not exact.recovery(wy / norm, -wx / norm, 1, family, held)["exact"]
    # the bundled irb120's full ranges lean the arm back over its base: there the azimuth is theta_1 + pi
    assert azimuth_error(*module.arm_samples(load_family("irb120"), lengths, 200, rng)) > 3


@pytest.mark.skipif(__import__("importlib").util.find_spec("eaik") is None, reason="needs the analytic extra")
def test_the_one_branch_wrist_has_one_solution_per_pose_and_the_bundled_irb120_several():
    """benchmarks/symbolic_ik.py branches: EAIK's full solution set (the analytic backend, within the limits)
    holds exactly one solution for every pose of the narrowed family, the generating angles; the bundled family's
    full ranges keep several (the shoulder, elbow and wrist branches)."""
    import argparse

    module = _symbolic_ik_module()
    one = module.branches(argparse.Namespace(family=ONE_BRANCH, configs=3, per_config=100, seed=0))
    assert one["one_solution"] == 1.0 and one["generator_missed"] == 0, one
    full = module.branches(argparse.Namespace(family="irb120", configs=3, per_config=100, seed=0))
    assert full["one_solution"] < 0.2 and full["most"] >= 4 and full["generator_missed"] == 0, full
