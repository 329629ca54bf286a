"""Symbolic IK against ground truth (issue 23, ``docs/symbolic.md`` "Exact IK"): what regression recovers of a
family's closed-form IK, directly from the graph's node inputs and through a trained graph model.

Every expression is judged by :func:`graphmatic_pl.symbolic.exact.recovery`: its constants rounded to 3 decimals,
sympy asked whether it inverts the family's symbolic forward kinematics (``IK(FK(theta, U), U) = theta``, the
identity the closed form satisfies), and its wrapped error measured in float64 on every split's arms (the
configurations of the dataset's manifest, each with ``--per-config`` joint angles drawn uniformly in the joint
ranges and their float64 FK) and on arms twice outside the training lengths (``outside``: the training arms'
lengths doubled and halved).

    # direct regression: node inputs (pose as the rotation matrix's entries, U_1..U_n) -> sin, cos of every joint
    python benchmarks/symbolic_ik.py direct --family dof3 --libraries operon gplearn --time-limit 60 \\
        --out docs/benchmarks/symbolic-ik-direct-dof3.json
    # the GNN route: a distillation's composed expressions ("ik" of distilled.json), with the teacher's errors
    python benchmarks/symbolic_ik.py composed runs/ours-symbolic-3/version_0/distilled/distilled.json \\
        --label m3 --out docs/benchmarks/symbolic-ik-gnn.json
    python benchmarks/symbolic_ik.py table docs/benchmarks/symbolic-ik-*.json     # the docs' tables
    python benchmarks/symbolic_ik.py teachers docs/symbolic/runs/*    # the GNN rows' fits
    python benchmarks/symbolic_ik.py rescore JSON...   # judge the found expressions again (after a change of
                                                       # exact.recovery), without searching again
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import context  # noqa: E402

from graphmatic_pl.kinematics.jacobian import dh_pose  # noqa: E402
from graphmatic_pl.symbolic import exact, expressions  # noqa: E402
from graphmatic_pl.symbolic.regress import EXACT_R2  # noqa: E402  (a front's fit to round-off)

#: Operon's primitives for direct regression from the rotation matrix's entries: the dof3 closed form is rational in
#: them (docs/symbolic.md), so sine, cosine and atan only widen the search.
DIRECT_SYMBOLS = "add,sub,mul,div,constant,variable"
#: ``--target tan`` fits the tangent on the samples within this many degrees of 0 (tan 75 deg = 3.7).
TAN_FIT_DEG = 75.0
SPLIT_ROLES = {"train": "train", "validation": "validation", "extrapolation": "extrapolation"}


def dh_rows(family, lengths: np.ndarray) -> dict[str, torch.Tensor]:
    """The D-H rows ``a, d, alpha, theta_off``, each (C, n) float64, of the arms of ``lengths`` (C, n)."""
    tables = [family.dh_table(u) for u in lengths]
    return {k: torch.as_tensor(np.stack([getattr(t, k) for t in tables])) for k in ("a", "d", "alpha", "theta_off")}


def arm_poses(family, lengths: np.ndarray, per_config: int, rng: np.random.Generator):
    """``(theta, dh, transform)``: for every arm of ``lengths`` (C, n), ``per_config`` joint angles uniform in the
    joint ranges (N, n), each sample's D-H rows (N, n) and its float64 pose (N, 4, 4): the chain's last D-H frame in
    its frame 0, as the datasets store it, without the family's base and tool."""
    lo = np.array([j.theta_range[0] for j in family.joints])
    hi = np.array([j.theta_range[1] for j in family.joints])
    count = len(lengths) * per_config
    theta = lo + (hi - lo) * rng.random((count, family.dof))
    dh = {k: v.repeat_interleave(per_config, dim=0) for k, v in dh_rows(family, lengths).items()}
    position, rotation = dh_pose(torch.as_tensor(theta), dh["a"], dh["d"], dh["alpha"], dh["theta_off"])
    transform = torch.eye(4, dtype=torch.float64).repeat(count, 1, 1)
    transform[:, :3, :3], transform[:, :3, 3] = rotation, position
    return theta, dh, transform


def arm_samples(family, lengths: np.ndarray, per_config: int, rng: np.random.Generator):
    """``(values, theta)``: :func:`arm_poses`' samples, their pose (``x, y, z, r11 .. r33``) and lengths (``U_1
    ..``) by name; theta (N, n)."""
    theta, _, transform = arm_poses(family, lengths, per_config, rng)
    arms = np.repeat(lengths, per_config, axis=0)
    values = {"x": transform[:, 0, 3], "y": transform[:, 1, 3], "z": transform[:, 2, 3]}
    values.update({f"r{i + 1}{j + 1}": transform[:, i, j] for i in range(3) for j in range(3)})
    values = {k: v.numpy() for k, v in values.items()}
    values.update({exact.length_name(k + 1): arms[:, k] for k in range(family.dof)})
    return values, theta


def split_arms(settings: dict) -> tuple[object, dict[str, np.ndarray]]:
    """The family and the link lengths (C, n) of the train, validation and extrapolation arms of the dataset of data
    ``settings`` (generated if missing), and the ``outside`` arms (the training arms' lengths doubled, then
    halved)."""
    import inspect

    from graphmatic_pl.data.datamodule import GraphMaticDataModule
    from graphmatic_pl.data.storage import read_manifest

    known = inspect.signature(GraphMaticDataModule).parameters
    module = GraphMaticDataModule(**{k: v for k, v in settings.items() if k in known})
    if not (module.folder / "manifest.json").is_file():
        module.prepare_data()
    manifest = read_manifest(module.folder)
    arms = {split: np.array([c["link_lengths"] for c in manifest["configurations"] if c["role"] == role])
            for split, role in SPLIT_ROLES.items()}
    arms["outside"] = np.concatenate([2 * arms["train"], 0.5 * arms["train"]])
    return module.spec().family, arms


def _samples(family, arms: dict[str, np.ndarray], per_config: int, seed: int):
    rng = np.random.default_rng(seed)
    return {split: arm_samples(family, lengths, per_config, rng) for split, lengths in arms.items()}


def _pick(front):
    """The simplest formula of a front that fits to round-off, else the most accurate."""
    exact_fits = [c for c in front if c.r2 >= EXACT_R2]
    return exact_fits[0] if exact_fits else min(front, key=lambda c: c.mse)


def branches(args) -> dict:
    """How many IK solutions a family's poses have within its joint ranges: ``--configs`` arms drawn by its length
    rule, ``--per-config`` joint angles each (uniform in the ranges), every pose solved exactly by the analytic
    backend (EAIK, all solutions within the limits, merged). A family whose poses all have one is one IK branch: its
    joint angles are a function of the pose, which regression can look for."""
    import importlib.util

    from graphmatic_pl.ik import solve
    from graphmatic_pl.kinematics import load_family

    if importlib.util.find_spec("eaik") is None:
        print("error: branches solves every pose by EAIK: pip install -e '.[analytic]'", file=sys.stderr)
        raise SystemExit(2)
    family = load_family(args.family)
    rng = np.random.default_rng(args.seed)
    lengths = np.stack([family.sample_link_lengths(rng) for _ in range(args.configs)])
    theta, dh, poses = arm_poses(family, lengths, args.per_config, rng)  # the poses direct regression fits
    theta = torch.as_tensor(theta)
    sol = solve(None, poses, dh, method="analytic", family=family)
    counts = sol.count.numpy()
    # the generating angles are among the solutions: the nearest one within 1e-6 rad (wrapped)
    gap = torch.remainder(sol.theta - theta[:, None] + math.pi, 2 * math.pi) - math.pi
    missed = int((gap.abs().amax(-1).masked_fill(~sol.converged, math.inf).amin(-1) > 1e-6).sum())
    result = {"family": args.family, "poses": int(len(counts)), "configs": args.configs,
              "per_config": args.per_config, "seed": args.seed, "context": context(),
              "one_solution": float(np.mean(counts == 1)), "none": float(np.mean(counts == 0)),
              "most": int(counts.max()), "mean": float(counts.mean()), "generator_missed": missed,
              "command": " ".join(["python", "benchmarks/symbolic_ik.py", *sys.argv[1:]])}
    print(f"{args.family}: {result['poses']} poses of {args.configs} arms, one solution within the ranges "
          f"{result['one_solution']:.2%}, none {result['none']:.2%}, at most {result['most']}, mean "
          f"{result['mean']:.3f}; generating angles not among the solutions: {missed}")
    return result


def direct(args) -> dict:
    """Direct regression from the node inputs to (sin theta_j, cos theta_j), one search per function and library
    (``--target tan``: to tan theta_j alone, judged as atan2(tan theta_j, 1))."""
    import sympy

    from graphmatic_pl.kinematics import load_family
    from graphmatic_pl.symbolic.regress import pareto_front

    requested = load_family(args.family)  # the requests are checked before any data is generated
    dof = requested.dof
    if args.target == "tan":  # tan theta is finite only where theta stays within [-90, 90] deg (the ends not drawn)
        wide = [j for j in args.joints or range(1, dof + 1) if not -math.pi / 2 - 1e-9 <
                requested.joints[j - 1].theta_range[0] <= requested.joints[j - 1].theta_range[1] < math.pi / 2 + 1e-9]
        if wide:
            print(f"error: --target tan: joints {wide} of {args.family} range beyond [-90, 90] deg", file=sys.stderr)
            raise SystemExit(2)
    if any(not 1 <= j <= dof for j in args.joints or ()):
        print(f"error: --joints {args.joints}: expected joints 1 to {dof} of {args.family}", file=sys.stderr)
        raise SystemExit(2)
    family, arms = split_arms({"family": args.family, "samples_per_config": 2000, "configs": args.configs,
                               "validation_samples": 2000, "seed": args.seed})
    samples = _samples(family, arms, args.per_config, args.seed + 1)
    fit_values, fit_theta = arm_samples(family, arms["train"], max(1, args.rows // len(arms["train"])),
                                        np.random.default_rng(args.seed + 2))
    names = [n for n in exact.POSE_NAMES["matrix"] + [exact.length_name(k + 1) for k in range(family.dof)]
             if np.ptp(fit_values[n]) > 1e-9 * max(1.0, np.abs(fit_values[n]).max())]
    X = np.stack([fit_values[n] for n in names], axis=1)
    fk = exact.symbolic_fk(family)
    rows = []
    joints = range(family.dof) if not args.joints else [j - 1 for j in args.joints]
    # sincos: (sin theta_j, cos theta_j), one search each; tan: tan theta_j alone, as atan2(tan theta_j, 1)
    functions = (np.sin, np.cos) if args.target == "sincos" else (np.tan,)
    for library in args.libraries:
        for j in joints:
            parts, seconds, seeds = [], 0.0, []
            for function in functions:
                best = None
                for restart in range(args.restarts):  # another seed until a fit to round-off is found
                    start = time.monotonic()
                    # the tangent's fit keeps off its poles: within +-TAN_FIT_DEG, a few rows near +-90 deg would
                    # hold nearly all of its squared error (the judge still measures every sample)
                    fit = (slice(None) if function is not np.tan
                           else np.abs(fit_theta[:, j]) < math.radians(TAN_FIT_DEG))
                    front = pareto_front(X[fit], function(fit_theta[fit, j]), names, library=library,
                                         time_limit=args.time_limit, seed=args.seed + restart,
                                         max_length=args.max_length, symbols=args.symbols)
                    seconds += time.monotonic() - start
                    picked = _pick(front)
                    if best is None or picked.mse < best.mse:
                        best = picked
                    if picked.r2 >= EXACT_R2:
                        break
                seeds.append(restart + 1)
                parts.append(best)
            if args.target == "sincos":
                s, c = (expressions.parse(p.text, names) for p in parts)
                r2 = {"r2_sin": parts[0].r2, "r2_cos": parts[1].r2}
            else:
                s, c, r2 = expressions.parse(parts[0].text, names), sympy.Integer(1), {"r2_tan": parts[0].r2}
            result = exact.recovery(s, c, j + 1, family, samples, fk=fk)
            rows.append({"route": "direct", "library": library, "family": args.family, "joint": j + 1,
                         "target": args.target, "seconds": seconds, "searches": seeds, **r2,
                         "sin": sympy.sstr(s), "cos": sympy.sstr(c), **result})
            print(f"{library} theta_{j + 1}: exact {result['exact']} (inverts FK {result['inverts_fk']}), "
                  f"{result['complexity']} nodes, {seconds:.0f} s: {result['expression']}", flush=True)
    return {"command": " ".join(sys.argv), "context": context(), "time_limit": args.time_limit, "rows_fit": len(X),
            "restarts": args.restarts, "max_length": args.max_length, "configs": args.configs, "seed": args.seed,
            "per_config": args.per_config, "symbols": args.symbols, "target": args.target,
            **({"tan_fit_within_deg": TAN_FIT_DEG} if args.target == "tan" else {}), "rows": rows}


def composed_sides(entry: dict):
    """A composed joint's ``sin`` and ``cos`` (``distilled.json``'s ``ik`` entry) as sympy expressions of real
    symbols, the form :func:`graphmatic_pl.symbolic.exact.recovery` judges."""
    import sympy

    s, c = sympy.sympify(entry["sin"]), sympy.sympify(entry["cos"])
    return tuple(e.xreplace({v: sympy.Symbol(str(v), real=True) for v in e.free_symbols}) for e in (s, c))


def composed(args) -> dict:
    """A distillation's composed expressions against the closed form, with the MLP teacher's errors on the same
    samples."""
    from graphmatic_pl.ik.solver import LearnedIK
    from graphmatic_pl.symbolic.distill import load_distilled

    out_rows = []
    for path, label in zip(args.distilled, args.label or [Path(p).parents[1].name for p in args.distilled]):
        distilled, ckpt = load_distilled(path)
        if "ik" not in distilled:
            raise SystemExit(f"{path}: no composed expressions (distil with a DE model, format 2)")
        model = LearnedIK.from_checkpoint(ckpt)
        data = dict(model.data)
        family, arms = split_arms(data)
        samples = _samples(family, arms, args.per_config, args.seed + 1)
        fk = exact.symbolic_fk(family)
        teacher = {}
        for split, (values, theta) in samples.items():
            pose = torch.eye(4, dtype=torch.float64).repeat(len(theta), 1, 1)
            pose[:, 0, 3], pose[:, 1, 3], pose[:, 2, 3] = (torch.as_tensor(values[k]) for k in "xyz")
            for i in range(3):
                for k in range(3):
                    pose[:, i, k] = torch.as_tensor(values[f"r{i + 1}{k + 1}"])
            lengths = np.stack([values[exact.length_name(k + 1)] for k in range(family.dof)], axis=1)
            predicted = model.predict(pose, dh_rows(family, lengths)).numpy()
            teacher[split] = np.abs(exact.wrap(predicted - theta))
        for j in range(family.dof):
            entry = distilled["ik"][f"theta_{j + 1}"]
            if "sin" not in entry:
                raise SystemExit(f"{path}: target {distilled['target']} (the benchmark takes sincos expressions)")
            s, c = composed_sides(entry)
            result = exact.recovery(s, c, j + 1, family, samples, fk=fk)
            row = {"route": "gnn", "label": label, "family": data["family"], "joint": j + 1,
                   "distilled": str(path), "options": distilled["options"],
                   "message_variance_share": distilled["message_variance_share"],
                   "fitted_components": distilled["fitted_components"], **result}
            for split, error in teacher.items():
                row[f"teacher_max_error_{split}"] = float(error[:, j].max())
                row[f"teacher_mean_error_{split}"] = float(error[:, j].mean())
                row[f"mean_error_unrounded_{split}"] = float(exact.angle_errors(
                    s, c, samples[split][0], samples[split][1][:, j]).mean())
            out_rows.append(row)
            print(f"{label} theta_{j + 1}: exact {result['exact']}, {result['complexity']} nodes, max error "
                  + ", ".join(f"{k[10:]} {v:.2e}" for k, v in result.items() if k.startswith("max_error_"))
                  + "; teacher " + ", ".join(f"{k} {v[:, j].max():.2e}" for k, v in teacher.items()), flush=True)
    return {"command": " ".join(sys.argv), "context": context(), "per_config": args.per_config, "seed": args.seed,
            "rows": out_rows}


def rescore(paths: list[str]) -> None:
    """Judge the rows of JSONs written before again after a change of :func:`graphmatic_pl.symbolic.exact.recovery`,
    on the same samples: a direct row's ``sin`` and ``cos`` as found, a graph row's composed expressions as its
    ``distilled.json`` holds them; nothing is searched or distilled again."""
    import sympy

    from graphmatic_pl.ik.solver import LearnedIK
    from graphmatic_pl.symbolic.distill import load_distilled

    for path in paths:
        result = json.loads(Path(path).read_text())
        # the samples' seed: recorded since it was; before, only in the command line (its default 0 where absent)
        found = re.search(r"--seed[ =](\d+)", result.get("command", ""))
        seed = result.get("seed", int(found.group(1)) if found else 0)
        cache = {}
        for row in result["rows"]:
            key = row["family"] if row["route"] == "direct" else row["distilled"]
            if key not in cache:
                if row["route"] == "direct":
                    family, arms = split_arms({"family": key, "samples_per_config": 2000,
                                               "configs": result.get("configs", 10), "validation_samples": 2000,
                                               "seed": seed})
                    ik = None
                else:  # the samples `composed` drew: the model's own data settings
                    distilled, ckpt = load_distilled(key)
                    family, arms = split_arms(dict(LearnedIK.from_checkpoint(ckpt).data))
                    ik = distilled["ik"]
                cache[key] = family, _samples(family, arms, result["per_config"], seed + 1), \
                    exact.symbolic_fk(family), ik
            family, samples, fk, ik = cache[key]
            if ik is None:
                s, c = (sympy.sympify(row[k], locals={n: sympy.Symbol(n, real=True) for n in
                                                      exact.POSE_NAMES["matrix"] + [exact.length_name(i + 1)
                                                                                     for i in range(family.dof)]})
                        for k in ("sin", "cos"))
            else:
                s, c = composed_sides(ik[f"theta_{row['joint']}"])
            row.update(exact.recovery(s, c, row["joint"], family, samples, fk=fk))
            print(f"{path}: {row.get('library', row.get('label'))} theta_{row['joint']}: exact {row['exact']}, "
                  f"{row['complexity']} nodes", flush=True)
        result["rescored"] = " ".join(sys.argv)
        tmp = Path(path).with_suffix(".tmp")
        tmp.write_text(json.dumps(result, indent=1))
        tmp.replace(path)


def teachers(folders: list[str]) -> str:
    """The docs' table of the GNN rows' fits: the settings that differ, the teacher's and the distilled and composed
    models' errors on extrapolation (their eval/ metrics), the message variance shares."""
    import yaml

    lines = ["| row | family | message size | phi_e sees the pose | samples per config x epochs | phi_v fitted to | "
             "position cm / geodesic deg on extrapolation: teacher | distilled layer | composed | variance shares | "
             "components fitted |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]

    def figure(value: float) -> str:
        return f"{value:.2f}" if value >= 0.01 else f"{value:.1e}"

    for folder in map(Path, folders):
        config = yaml.safe_load((folder / "config.yaml").read_text())
        distilled = json.loads((folder / "distilled" / "distilled.json").read_text())
        figures = []
        for suffix in ("", "-distilled", "-composed"):
            path = folder / "eval" / f"test-extrapolation{suffix}" / "metrics.json"
            m = json.loads(path.read_text())["extrapolation"] if path.is_file() else None
            figures.append(f"{figure(m['pos_err_cm_mean'])} / {figure(m['geo_err_deg_mean'])}" if m else "–")
        data, model = config["data"], config["model"]
        size = str(model["message_size"])
        if model.get("message_kl"):
            size += f", KL {model['message_kl']:g}"
        if model.get("message_lengths", "mlp") == "linear":
            size += ", linear in U"
        target = distilled["options"].get("node_target", "teacher")
        shares = ", ".join(f"{v:.3f}" for v in distilled["message_variance_share"])
        kl = (f" (KL {', '.join(f'{v:.2f}' for v in distilled['message_kl'])} nats)" if "message_kl" in distilled
              else "")
        lines.append(f"| {folder.name} | {Path(data['family']).stem} | {size} | "
                     f"{'yes' if model.get('message_pose', True) else 'no'} | {data['samples_per_config']:,} x "
                     f"{config['trainer']['max_epochs']} | {target} | {' | '.join(figures)} | {shares}{kl} | "
                     f"{', '.join(map(str, distilled['fitted_components']))} |")
    return "\n".join(lines)


def table(paths: list[str]) -> str:
    """The docs' table of every row of the given JSONs."""
    lines = ["| route | row | joint | exact | inverts FK | nodes | max error (rad), constants rounded: train / "
             "validation / extrapolation / outside | unrounded | teacher | mean error on extrapolation (rad): "
             "expression / teacher | fit R² sin / cos | seconds |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for path in paths:
        for r in json.loads(Path(path).read_text())["rows"]:
            errors = " / ".join(f"{r.get(f'max_error_{s}', math.nan):.1e}" for s in (*SPLIT_ROLES, "outside"))
            unrounded = " / ".join(f"{r[f'max_error_unrounded_{s}']:.1e}" for s in (*SPLIT_ROLES, "outside")
                                   if f"max_error_unrounded_{s}" in r) or "–"
            teacher = " / ".join(f"{r[f'teacher_max_error_{s}']:.1e}" for s in (*SPLIT_ROLES, "outside")
                                 if f"teacher_max_error_{s}" in r) or "–"
            mean = (f"{r['mean_error_unrounded_extrapolation']:.1e} / {r['teacher_mean_error_extrapolation']:.1e}"
                    if "teacher_mean_error_extrapolation" in r else "–")
            r2 = (f"{r['r2_sin']:.6f} / {r['r2_cos']:.6f}" if "r2_sin" in r
                  else f"tan {r['r2_tan']:.6f}" if "r2_tan" in r else "–")
            name = r.get("library") or r.get("label")
            seconds = f"{r['seconds']:.0f}" if "seconds" in r else "–"
            yes = {True: "yes", False: "no"}
            family = Path(r["family"]).stem
            lines.append(f"| {r['route']} | {name} ({family}) | {r['joint']} | {yes[r['exact']]} | "
                         f"{yes[r['inverts_fk']]} | {r['complexity']} | {errors} | {unrounded} | {teacher} | {mean} | "
                         f"{r2} | {seconds} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    d = sub.add_parser("direct")
    d.add_argument("--family", default="dof3")
    d.add_argument("--libraries", nargs="+", default=["operon", "gplearn"])
    d.add_argument("--time-limit", type=float, default=60.0, help="seconds per search (one per sin and cos)")
    d.add_argument("--max-length", type=int, default=30)
    d.add_argument("--restarts", type=int, default=1,
                   help="searches (seeds) per function at most, stopping at the first fit to round-off")
    d.add_argument("--rows", type=int, default=2000)
    d.add_argument("--joints", type=int, nargs="+", help="the joints to search, 1-based (default: all)")
    d.add_argument("--target", choices=("sincos", "tan"), default="sincos",
                   help="what is regressed: sin and cos of each joint, or its tangent (joints within +-90 deg)")
    d.add_argument("--symbols", default=DIRECT_SYMBOLS,
                   help=f"Operon's primitives (default {DIRECT_SYMBOLS}; a wrist centre's azimuth needs sqrt)")
    b = sub.add_parser("branches", help="IK solutions per pose within the family's joint ranges (EAIK)")
    b.add_argument("--family", default="irb120")
    c = sub.add_parser("composed")
    c.add_argument("distilled", nargs="+")
    c.add_argument("--label", nargs="+")
    for p in (d, c, b):
        p.add_argument("--configs", type=int, default=10)
        p.add_argument("--per-config", type=int, default=500, help="joint angles per arm of every split")
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--out", type=Path)
    t = sub.add_parser("table")
    t.add_argument("json", nargs="+")
    r = sub.add_parser("rescore")
    r.add_argument("json", nargs="+")
    f = sub.add_parser("teachers")
    f.add_argument("folders", nargs="+", help="fit folders with distilled/ and eval/ (docs/symbolic/runs/*)")
    args = parser.parse_args()
    if args.command == "teachers":
        print(teachers(args.folders))
        return
    if args.command == "table":
        print(table(args.json))
        return
    if args.command == "rescore":
        rescore(args.json)
        return
    result = {"direct": direct, "composed": composed, "branches": branches}[args.command](args)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text(json.dumps(result, indent=1))
        tmp.replace(args.out)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
