"""Your own robot in four commands, run end to end on a URDF: from-urdf, fit, solve (in the URDF's frames, every
answer checked for collisions), to-urdf.

The URDF is the example UR5e (``examples/ur5e/urdf/ur5e.urdf``: ROS's layout, the controller's ``base`` below
``base_link`` by half a turn, so the family has a ``tool``; multi-turn joints of +-2 pi; collision shapes of its own,
three of them meshes), taken as the robot itself (``--scale 1 1``, which keeps its shapes); ``--urdf`` and
``--scale`` take another (ROS's UR5 of the tests, ``--scale 0.8 1.2``, was the first run's).
The targets of ``solve --frame robot`` are the fit's extrapolation targets (``predictions.parquet``, chain frames)
turned into the URDF's frames by the family's base and tool, with the current joint state of a user (the dataset's
theta_ref, within 10 degrees) as the RG reference. Each step is skipped when its output exists, so a rerun resumes
(``fit`` resumes from its ``last.ckpt`` as ``fit --ckpt_path last`` does). Prints the figures as Markdown and writes
``--out`` (JSON).

    python studies/own_robot.py --out docs/benchmarks/own-robot.json
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from graphmatic_pl.run_folder import evaluation_file

REPO = Path(__file__).resolve().parents[1]
URDF = REPO / "examples" / "ur5e" / "urdf" / "ur5e.urdf"


def _run(args: list[str], folder: Path) -> tuple[float, str]:
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "graphmatic_pl", *args], cwd=folder, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"{' '.join(args)} failed ({done.returncode}): {done.stderr.strip().splitlines()[-1]}")
    return time.perf_counter() - started, done.stdout + done.stderr


def robot_targets(predictions: Path, family_file: Path, out: Path) -> None:
    """The chain-frame targets of ``predictions`` (x, y, z, roll, pitch, yaw) as the tool's pose in the robot frame
    (x, y, z, qw, qx, qy, qz), with their D-H rows, theta_ref and the true angles."""
    import numpy as np
    import pandas as pd
    import torch

    from graphmatic_pl.kinematics import load_family
    from graphmatic_pl.kinematics.pose import matrix_to_quat, rpy_to_matrix

    family = load_family(family_file)
    frame = pd.read_parquet(predictions)
    chain = torch.eye(4, dtype=torch.float64).repeat(len(frame), 1, 1)
    chain[:, :3, :3] = rpy_to_matrix(torch.tensor(frame[["roll", "pitch", "yaw"]].to_numpy()))
    chain[:, :3, 3] = torch.tensor(frame[["x", "y", "z"]].to_numpy())
    robot = torch.from_numpy(family.base_matrix()) @ chain @ torch.from_numpy(family.tool_matrix())
    dof = family.dof
    keep = [f"{k}_{i}" for i in range(1, dof + 1) for k in ("a", "d", "alpha", "theta_off")]
    keep += [f"theta_ref_{i}" for i in range(1, dof + 1)] + [f"theta_true_{i}" for i in range(1, dof + 1)]
    out_frame = frame[keep].copy()
    out_frame[["x", "y", "z"]] = robot[:, :3, 3].numpy()
    out_frame[["qw", "qx", "qy", "qz"]] = matrix_to_quat(robot[:, :3, :3]).numpy()
    out_frame.to_parquet(out)
    assert np.isfinite(out_frame.to_numpy()).all()


def main(argv: list[str] | None = None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--folder", type=Path, default=Path("runs/studies/own_robot"))
    parser.add_argument("--out", type=Path, default=None, help="write the figures as JSON")
    parser.add_argument("--urdf", type=Path, default=URDF, help="the robot")
    parser.add_argument("--base", default="base", help="its base link")
    parser.add_argument("--tip", default="tool0", help="its tip link")
    parser.add_argument("--scale", nargs=2, default=["1", "1"], help="from-urdf's --scale")
    args = parser.parse_args(argv)
    folder = args.folder.resolve()
    folder.mkdir(parents=True, exist_ok=True)
    # each step's time, kept across reruns (a rerun skips the steps done and reports their first times)
    timings = folder / "seconds.json"
    seconds = json.loads(timings.read_text()) if timings.is_file() else {}
    logs = {}
    steps = [
        ("from-urdf", folder / "arm.yaml", ["family", "from-urdf", str(args.urdf.resolve()), "--base", args.base,
                                           "--tip", args.tip, "--scale", *args.scale, "--name", "my_robot", "-o",
                                           "arm.yaml"]),
        ("fit", evaluation_file(folder / "runs" / "quickstart-ur5" / "version_0", "metrics.json"),
         ["fit", "--config", "quickstart-ur5.yaml", "--data.family", "arm.yaml", "--trainer.enable_progress_bar=false"]
         + (["--ckpt_path", "last"] if (folder / "runs" / "quickstart-ur5").is_dir() else [])),
    ]
    for name, output, command in steps:
        if not output.is_file():
            seconds[name], logs[name] = _run(command, folder)
            timings.write_text(json.dumps(seconds))
    run = folder / "runs" / "quickstart-ur5" / "version_0"
    targets = folder / "targets_robot_frame.parquet"
    if not targets.is_file():
        robot_targets(evaluation_file(run, "predictions.parquet"), folder / "arm.yaml", targets)
    for name, output, command in [
        ("solve", folder / "solutions.parquet", ["solve", "--ckpt_path", str(run), "--frame", "robot", "--input",
                                                 targets.name, "--output", "solutions.parquet", "--check-collision"]),
        ("to-urdf", folder / "arm.urdf", ["family", "to-urdf", "arm.yaml", "-o", "arm.urdf"]),
    ]:
        if not output.is_file():
            seconds[name], logs[name] = _run(command, folder)
            timings.write_text(json.dumps(seconds))
    import pandas as pd

    metrics = json.loads(evaluation_file(run, "metrics.json").read_text())
    solved = pd.read_parquet(folder / "solutions.parquet")
    ext = metrics["extrapolation"]
    result = {
        "seconds": seconds,
        "extrapolation": ext,
        "solve": {"targets": len(solved), "converged": float(solved["converged"].mean()),
                  "median_pos_err_mm": float(solved["pos_err_mm"].median()),
                  "max_pos_err_mm": float(solved["pos_err_mm"].max()),
                  "median_rot_err_rad": float(solved["rot_err_rad"].median()),
                  "mean_iterations": float(solved["iterations"].mean()),
                  "collision": solved["collision"].value_counts().to_dict()},
        "solve_log": logs.get("solve", "").strip().splitlines()[-2:] if "solve" in logs else None,
    }
    lines = ["| step | seconds (- where an earlier run did it before the times were kept) |", "|---|---|"]
    for name in ("from-urdf", "fit", "solve", "to-urdf"):
        lines.append(f"| {name} | {seconds[name]:.1f} |" if name in seconds else f"| {name} | - |")
    lines.append(f"\nfit, tested on the extrapolation configuration: position {ext['pos_err_cm_mean']:.2f} cm mean "
                 f"(baseline theta_ref {ext['baseline_pos_err_cm_mean']:.2f}), geodesic {ext['geo_err_deg_mean']:.2f} "
                 f"deg (baseline {ext['baseline_geo_err_deg_mean']:.2f})")
    s = result["solve"]
    lines.append(f"\nsolve --frame robot: {s['targets']} targets, {s['converged']:.2%} within 1 mm and 0.01 rad of the "
                 f"tool's pose, median {s['median_pos_err_mm']:.3g} mm / {s['median_rot_err_rad']:.3g} rad, "
                 f"{s['mean_iterations']:.2f} iterations on average; --check-collision: "
                 + ", ".join(f"{v:,} {k}" for k, v in sorted(s["collision"].items())))
    out = "\n".join(lines)
    print(out)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"command": "python studies/own_robot.py " + " ".join(argv or []), **result},
                                       indent=1, default=str) + "\n")
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
