"""Does the gap to the paper's loss close with epochs? RG-N-3-2-32 and DE-F-3-2-32 at the paper's data size.

The cpu scale of ``reproduce`` trains the 3-DOF rows 20 epochs (one-cycle over 20); the paper trains up to 1000
with early stopping after 10. Here each row is fitted at its config's own size (the paper's: 10 configurations x
500,000 samples, batch 5000) for up to ``--epochs`` epochs (one-cycle over them, early stopping with patience 10,
``configs/defaults.yaml``), phi_e in float32 as the grid; its best checkpoint is tested on the validation and
extrapolation splits. The early-stop loss of every epoch is read back from the fit's TensorBoard events and drawn
against the paper's final loss (Table I) and the cpu scale's 20-epoch loss (``docs/results/cpu``).

Writes ``--out`` (JSON: the curves, the fits and the test figures) and ``--figure`` (PNG); prints a Markdown table.
Resumes when rerun (``runs/studies/training_length/<row>``: a killed fit goes on from its last epoch).

    python studies/training_length.py --epochs 200
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

try:
    from studies._runs import fit_and_test
except ImportError:  # run as a script
    from _runs import fit_and_test

ROWS = ("rg-n-3-2-32", "de-f-3-2-32")
SPLITS = ("validation", "extrapolation")
PAPER_TABLE = Path(__file__).resolve().parents[1] / "graphmatic_pl" / "paper" / "table1_learning.csv"
CPU_RECORDS = Path(__file__).resolve().parents[1] / "docs" / "results" / "cpu"


def epoch_losses(version: Path, tag: str = "early_stop/loss") -> list[float]:
    """The early-stop loss of every epoch of a fit, from its TensorBoard events (the last value per epoch: a
    resumed fit logs an epoch again). Lightning 2.6 logs a value logged on epochs only under its own name and one
    logged on steps and epochs as ``<name>_epoch``; both are looked for."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    by_epoch: dict[int, float] = {}
    for events in sorted(version.glob("events.out.tfevents.*")):
        acc = EventAccumulator(str(events), size_guidance={"scalars": 0})
        acc.Reload()
        tags = acc.Tags()["scalars"]
        name = tag if tag in tags else f"{tag}_epoch"
        if name not in tags or "epoch" not in tags:
            continue
        epochs = {e.step: int(e.value) for e in acc.Scalars("epoch")}
        for event in acc.Scalars(name):
            by_epoch[epochs.get(event.step, len(by_epoch))] = float(event.value)
    return [by_epoch[e] for e in sorted(by_epoch)]


def paper_loss(row: str) -> float:
    """The paper's final training loss of a row (Table I)."""
    with open(PAPER_TABLE) as f:
        for line in csv.DictReader(f):
            if line["name"].lower() == row:
                return float(line["train_loss"])
    raise KeyError(row)


def cpu_scale_loss(row: str) -> float | None:
    """The best early-stop loss of the row at the cpu scale (20 epochs), from ``docs/results/cpu``."""
    path = CPU_RECORDS / f"{row}.json"
    return json.loads(path.read_text())["fit"]["best_early_stop_loss"] if path.is_file() else None


def figure(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(5.5 * len(results), 4), squeeze=False)
    for ax, (row, r) in zip(axes[0], results.items()):
        curve = r["early_stop_loss_per_epoch"]
        ax.semilogy(range(1, len(curve) + 1), curve, label="early-stop loss, this fit")
        ax.axhline(r["paper_loss"], color="k", ls="--", label=f"paper, final ({r['paper_loss']:g})")
        if r.get("cpu_scale_loss"):
            ax.axhline(r["cpu_scale_loss"], color="tab:orange", ls=":",
                       label=f"cpu scale, 20 epochs ({r['cpu_scale_loss']:.4f})")
        ax.axhline(r["baseline_loss"], color="grey", ls="-.", label=f"baseline ({r['baseline_loss']:.4f})")
        ax.set_title(f"{row.upper()}, 10 x 500,000 samples")
        ax.set_xlabel("epoch")
        ax.set_ylabel("MSE of theta (rad²)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def table(results: dict) -> str:
    lines = ["| row | epochs run | best epoch | early-stopped | best early-stop loss | paper's loss "
             "| cpu scale (20 ep.) | validation cm | extrapolation cm | fit s |", "|---" * 10 + "|"]
    for row, r in results.items():
        cpu = f"{r['cpu_scale_loss']:.4f}" if r.get("cpu_scale_loss") else "–"
        lines.append(f"| {row.upper()} | {r['epochs_run']} | {r['best_epoch']} | {r['early_stopped']} "
                     f"| {r['best_early_stop_loss']:.5f} | {r['paper_loss']:g} | {cpu} "
                     f"| {r['validation']['pos_err_cm_mean']:.2f} | {r['extrapolation']['pos_err_cm_mean']:.2f} "
                     f"| {r['fit_seconds']:.0f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", nargs="+", default=list(ROWS))
    parser.add_argument("--epochs", type=int, default=200, help="one-cycle horizon and maximum epochs")
    parser.add_argument("--runs", type=Path, default=Path("runs/studies"))
    parser.add_argument("--out", type=Path, default=Path("docs/benchmarks/training-length.json"))
    parser.add_argument("--figure", type=Path, default=Path("docs/figures/training-length.png"))
    args = parser.parse_args(argv)
    results = {}
    for row in args.rows:
        overrides = [f"--trainer.max_epochs={args.epochs}", f"--model.schedule_epochs={args.epochs}",
                     "--model.message_precision=32"]
        r = fit_and_test("training_length", row, row, overrides, SPLITS, runs=args.runs)
        r["early_stop_loss_per_epoch"] = epoch_losses(args.runs / "training_length" / row / "version_0")
        r["paper_loss"] = paper_loss(row)
        r["cpu_scale_loss"] = cpu_scale_loss(row)
        r["baseline_loss"] = r["validation"]["baseline_loss"]
        results[row] = r
        print(f"{row}: {r['epochs_run']} epochs, best loss {r['best_early_stop_loss']:.5f}", file=sys.stderr,
              flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"command": "python studies/training_length.py " + " ".join(argv or []),
                                    "rows": results}, indent=1) + "\n")
    figure(results, args.figure)
    out = table(results)
    print(out)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
