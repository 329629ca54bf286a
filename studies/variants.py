"""Beyond the paper's model: its RG-N-6-4-35 against our variants, on the same data, seeds and budget.

Variants (config options of the same layer and module, ``docs/models.md``):

* ``paper``: ``rg-n-6-4-35``, the paper's row;
* ``residual``: ``ours-rg-n-6-res``, the wrapped residual theta - theta_ref as the target;
* ``feedback``: ``ours-rg-n-6-fb``, the pose error of theta_ref on every node, and the residual target;
* ``feedback-3``: the same with three feedback rounds (shared weights), ``--model.rounds=3``;
* ``feedback-3-fk``: that with the forward-kinematics loss beside the angle loss (``--model.pose_loss=1``);
* ``feedback-5``: five feedback rounds; ``feedback-3-messages-3``: three feedback rounds of three message rounds;
  ``feedback-3-70``: ``feedback-3`` with 70 hidden units in place of 35;
* ``messages-3`` (``-unshared``): the paper's row with three rounds of message passing (one layer shared by the
  rounds, or one layer per round); ``residual-messages-3``: the same on the residual target;
* ``de-*``: DE-N-6-4-35 as the paper's, with the (sin, cos) target, with the FK loss beside it or alone, and alone
  with three message rounds; ``de-fk-70``: ``de-fk`` with 70 hidden units in place of 35;
* ``rg3-*``, ``de3-*``: the same ideas on RG-N-3-2-32 and DE-F-3-2-32; ``de3-fk-64``: ``de3-fk`` with 64 hidden
  units in place of 32;
* ``ik3-*``, ``ik6-*``: the generative heads of ``ours-ik-3`` and ``ours-ik-6`` (``wta``, ``von-mises``, ``flow``;
  ``ik6-ur5-wta`` on the UR5 family); their
  multi-solution figures (coverage, distinct solutions) come from ``benchmarks/ik.py`` on these checkpoints.

Each is fitted at the given scale (one-cycle over ``--epochs``), its best checkpoint tested on the validation and
extrapolation splits, and a Markdown table printed: test loss against the baseline's (theta = theta_ref for RG,
the circular mean for DE), position and geodesic errors, and the fit's time. Resumes when rerun
(``runs/studies/variants/<name>-s<samples>-e<epochs>[-seed<k>]``); ``--samples 0`` keeps the config's own data size.

``--seeds K`` fits every variant with training seeds 0..K-1 (``seed_everything``: initial weights and data order;
the dataset is the same) and prints each figure as the mean ± the sample standard deviation over the seeds with
the seeds' values: a ranking is only as good as its spread. ``--json FILE`` writes every seed's figures, the means
and spreads, the command and the machine (commit them under ``docs/benchmarks/``).

    python studies/variants.py --samples 20000 --epochs 20 --variants feedback-3 feedback-5 --seeds 3 \
        --extra=--data.batch_size=1000 --json docs/benchmarks/variants-rg6-feedback.json
"""

from __future__ import annotations

import argparse
import json
import shlex
import statistics
import sys
from pathlib import Path

try:
    from studies._runs import add_scale_arguments, fit_and_test, scale_overrides
except ImportError:  # run as a script
    from _runs import add_scale_arguments, fit_and_test, scale_overrides

VARIANTS = {
    # RG-6: the paper's row against ours
    "paper": ("rg-n-6-4-35", []),
    "residual": ("ours-rg-n-6-res", []),
    "feedback": ("ours-rg-n-6-fb", []),
    "feedback-3": ("ours-rg-n-6-fb", ["--model.rounds=3"]),
    "feedback-3-fk": ("ours-rg-n-6-fb", ["--model.rounds=3", "--model.pose_loss=1"]),
    "feedback-5": ("ours-rg-n-6-fb", ["--model.rounds=5"]),
    "feedback-3-messages-3": ("ours-rg-n-6-fb", ["--model.rounds=3", "--model.message_rounds=3"]),
    "feedback-3-70": ("ours-rg-n-6-fb", ["--model.rounds=3", "--model.hidden_units=70"]),
    "messages-3": ("rg-n-6-4-35", ["--model.message_rounds=3"]),
    "messages-3-unshared": ("rg-n-6-4-35", ["--model.message_rounds=3", "--model.share_rounds=false"]),
    "residual-messages-3": ("ours-rg-n-6-res", ["--model.message_rounds=3"]),
    # DE-6
    "de-paper": ("de-n-6-4-35", []),
    "de-sincos": ("de-n-6-4-35", ["--model.target=sincos"]),
    "de-sincos-fk": ("de-n-6-4-35", ["--model.target=sincos", "--model.pose_loss=1"]),
    "de-fk": ("de-n-6-4-35", ["--model.target=sincos", "--model.angle_loss=0", "--model.pose_loss=1"]),
    "de-fk-messages-3": ("de-n-6-4-35", ["--model.target=sincos", "--model.angle_loss=0", "--model.pose_loss=1",
                                         "--model.message_rounds=3"]),
    "de-fk-70": ("de-n-6-4-35", ["--model.target=sincos", "--model.angle_loss=0", "--model.pose_loss=1",
                                 "--model.hidden_units=70"]),
    # 3 DOF
    "rg3-paper": ("rg-n-3-2-32", []),
    "rg3-feedback-3": ("rg-n-3-2-32", ["--data.feedback=true", "--model.target=residual", "--model.rounds=3"]),
    # issue 21: the feedback rounds as before it (the last round's loss alone, no guard), and each change alone
    "rg3-feedback-3-before": ("rg-n-3-2-32", ["--data.feedback=true", "--model.target=residual", "--model.rounds=3",
                                              "--model.round_loss=last", "--model.accept_if_better=false"]),
    "rg3-feedback-3-unguarded": ("rg-n-3-2-32", ["--data.feedback=true", "--model.target=residual",
                                                 "--model.rounds=3", "--model.accept_if_better=false"]),
    "de3-paper": ("de-f-3-2-32", []),
    "de3-sincos": ("de-f-3-2-32", ["--model.target=sincos"]),
    "de3-fk": ("de-f-3-2-32", ["--model.target=sincos", "--model.angle_loss=0", "--model.pose_loss=1"]),
    "de3-sincos-fk": ("de-f-3-2-32", ["--model.target=sincos", "--model.pose_loss=1"]),
    "de3-fk-64": ("de-f-3-2-32", ["--model.target=sincos", "--model.angle_loss=0", "--model.pose_loss=1",
                                  "--model.hidden_units=64"]),
    # issue 22: the generative DE heads, every solution of a pose (docs/models.md), at the same data and budget
    "ik3-wta": ("ours-ik-3", []),
    "ik3-von-mises": ("ours-ik-3", ["--model.head=von_mises"]),
    # ours-ik-6 as it was when they ran: the WTA head, the FK loss, 30 epochs
    "ik6-wta": ("ours-ik-6", ["--model.head=wta", "--model.pose_loss=1", "--model.schedule_epochs=30",
                              "--trainer.max_epochs=30"]),
    "ik6-von-mises": ("ours-ik-6", ["--model.head=von_mises", "--model.pose_loss=1", "--model.schedule_epochs=30",
                                    "--trainer.max_epochs=30"]),
    # the flow's step is about 5x the others' (zuko's splines): at about the same wall-clock budget, a third of the
    # epochs, and its likelihood alone (IKFlow's objective; each FK-loss sample doubles the step)
    "ik6-flow": ("ours-ik-6", ["--model.head=flow", "--model.pose_loss=0", "--model.schedule_epochs=10",
                               "--trainer.max_epochs=10"]),
    # the same at about the WTA's wall-clock time (913 s for 30 epochs): 25 epochs
    "ik6-flow-25": ("ours-ik-6", ["--model.head=flow", "--model.pose_loss=0", "--model.schedule_epochs=25",
                                  "--trainer.max_epochs=25"]),
    # the flow sampled in 2 passes per transform (a coupling flow) instead of one per joint: the one-pose latency
    "ik6-flow-p2": ("ours-ik-6", ["--model.head=flow", "--model.pose_loss=0", "--model.schedule_epochs=10",
                                  "--trainer.max_epochs=10", "--model.flow_passes=2"]),
    # the 2-pass flow at scale (issue 22, best of 32 before refinement): 30 epochs, run with --samples 100000
    "ik6-flow-p2-long": ("ours-ik-6", ["--model.head=flow", "--model.pose_loss=0", "--model.schedule_epochs=30",
                                       "--trainer.max_epochs=30", "--model.flow_passes=2"]),
    # and with a larger flow: 6 transforms of 256-unit networks in place of 3 of 64
    "ik6-flow-p2-large": ("ours-ik-6", ["--model.head=flow", "--model.pose_loss=0", "--model.schedule_epochs=20",
                                        "--trainer.max_epochs=20", "--model.flow_passes=2",
                                        "--model.flow_transforms=6", "--model.flow_hidden=256"]),
    # the large flow trained with every solution of a pose equally likely (model.balance_solutions)
    "ik6-flow-p2-large-balanced": ("ours-ik-6", ["--model.head=flow", "--model.pose_loss=0",
                                                 "--model.schedule_epochs=20", "--trainer.max_epochs=20",
                                                 "--model.flow_passes=2", "--model.flow_transforms=6",
                                                 "--model.flow_hidden=256", "--model.balance_solutions=true"]),
    "ik5-wta": ("ours-ik-5", []),
    "ik6-wta-angle": ("ours-ik-6", ["--model.head=wta", "--model.pose_loss=0", "--model.schedule_epochs=30",
                                    "--trainer.max_epochs=30"]),
    "ik3-flow": ("ours-ik-3", ["--model.head=flow", "--model.pose_loss=0", "--model.schedule_epochs=10",
                               "--trainer.max_epochs=10"]),
    "ik6-ur5-wta": ("ours-ik-6", ["--data.family=ur5", "--model.head=wta", "--model.pose_loss=1",
                                  "--model.schedule_epochs=30", "--trainer.max_epochs=30"]),
    "ik6-ur5-flow": ("ours-ik-6", ["--data.family=ur5", "--model.head=flow", "--model.pose_loss=0",
                                   "--model.schedule_epochs=10", "--trainer.max_epochs=10"]),
}
SPLITS = ("validation", "extrapolation")


def _seconds(value: float) -> str:
    return "–" if value != value else f"{value:.0f}"  # NaN: not known


def table(results: list[dict]) -> str:
    lines = ["| variant | split | loss / baseline's | position cm, mean (baseline) | geodesic deg, mean (baseline) "
             "| best epoch | fit s |", "|---|---|---|---|---|---|---|"]
    for r in results:
        for split in SPLITS:
            if split not in r:
                continue
            m = r[split]
            lines.append(f"| {r['name']} | {split} | {m['loss'] / m['baseline_loss']:.3f} "
                         f"| {m['pos_err_cm_mean']:.2f} ({m['baseline_pos_err_cm_mean']:.2f}) "
                         f"| {m['geo_err_deg_mean']:.2f} ({m['baseline_geo_err_deg_mean']:.2f}) "
                         f"| {r['best_epoch']} | {_seconds(r['fit_seconds'])} |")
    return "\n".join(lines)


#: The figures of a seed that :func:`spread` summarises, keys of a split's metrics (``loss_ratio``: its loss over
#: the baseline's); the shares of samples made worse than theta_ref where an RG run's metrics have them.
FIGURES = ("loss_ratio", "pos_err_cm_mean", "geo_err_deg_mean", "pos_err_cm_max", "pos_err_cm_worse_than_ref_pct",
           "geo_err_deg_worse_than_ref_pct")


def _figure(metrics: dict, key: str) -> float:
    return metrics["loss"] / metrics["baseline_loss"] if key == "loss_ratio" else metrics[key]


def spread(results: list[dict]) -> dict:
    """Per split and figure of :data:`FIGURES`, over the seeds' results of one variant: ``values`` (seed order),
    ``mean``, ``std`` (sample standard deviation; 0 for one seed) and ``std_pct`` (of the mean)."""
    out: dict = {}
    for split in SPLITS:
        if not all(split in r for r in results):
            continue
        out[split] = {}
        for key in FIGURES:
            if key != "loss_ratio" and not all(key in r[split] for r in results):
                continue
            values = [_figure(r[split], key) for r in results]
            mean = statistics.fmean(values)
            std = statistics.stdev(values) if len(values) > 1 else 0.0
            out[split][key] = {"values": values, "mean": mean, "std": std,
                               "std_pct": 100 * std / abs(mean) if mean else float("nan")}
    return out


def spread_table(summaries: dict[str, dict], seeds: int) -> str:
    """The variants' figures over ``seeds`` seeds: mean ± std (the seeds' values)."""
    def cell(f: dict) -> str:
        return f"{f['mean']:.3f} ± {f['std']:.3f} ({', '.join(f'{v:.3f}' for v in f['values'])})"

    keys = [k for k in FIGURES if any(k in figures for summary in summaries.values() for figures in summary.values())]
    lines = [f"over {seeds} seeds: mean ± sample std (each seed's value)", "",
             "| variant | split | " + " | ".join(keys) + " |", "|---|---|" + "---|" * len(keys)]
    for name, summary in summaries.items():
        for split, figures in summary.items():
            lines.append(f"| {name} | {split} | " + " | ".join(cell(figures[k]) if k in figures else "–" for k in keys)
                         + " |")
    return "\n".join(lines)


def from_metrics(specs: list[str]) -> list[dict]:
    """Results of runs made outside this study, from their ``metrics.json`` files:
    ``NAME=FILE[,FILE...]`` (each file's splits merged; fit figures unknown)."""
    results = []
    for spec in specs:
        name, _, files = spec.partition("=")
        merged: dict = {"name": name, "best_epoch": "–", "fit_seconds": float("nan")}
        for file in files.split(","):
            merged.update(json.loads(Path(file).read_text()))
        results.append(merged)
    return results


def main(argv: list[str] | None = None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_scale_arguments(parser, samples=100_000, epochs=30)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--runs", type=Path, default=Path("runs/studies"))
    parser.add_argument("--extra", nargs="*", default=[], help="more overrides for every variant")
    parser.add_argument("--from-metrics", nargs="+", metavar="NAME=FILE[,FILE]",
                        help="only tabulate runs made elsewhere, from their metrics.json files")
    parser.add_argument("--seeds", type=int, default=1, help="training seeds 0..K-1 per variant")
    parser.add_argument("--json", type=Path, default=None, help="write every seed's figures and their spread here")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds {args.seeds}: expected >= 1")
    if args.from_metrics:
        out = table(from_metrics(args.from_metrics))
        print(out)
        return out
    results, by_variant = [], {}
    for name in args.variants:
        config, overrides = VARIANTS[name]
        scale = scale_overrides(args.samples, args.epochs)
        if not args.samples:  # the config's own data size
            scale = [o for o in scale if not o.startswith("--data.samples_per_config")]
        for seed in range(args.seeds):
            # seed 0 is the configs' own seed_everything: its run folder keeps the name it had before --seeds
            suffix, seeding = (f"-seed{seed}", [f"--seed_everything={seed}"]) if seed else ("", [])
            result = fit_and_test("variants", f"{name}-s{args.samples}-e{args.epochs}{suffix}", config,
                                  [*scale, "--model.message_precision=32", *overrides, *args.extra, *seeding],
                                  SPLITS, runs=args.runs)
            results.append({**result, "name": name if args.seeds == 1 else f"{name} (seed {seed})", "seed": seed})
            by_variant.setdefault(name, []).append(results[-1])
            print(table(results[-1:]).splitlines()[-1], file=sys.stderr, flush=True)
    out = table(results)
    summaries = {name: spread(runs) for name, runs in by_variant.items()}
    if args.seeds > 1:
        out += "\n\n" + spread_table(summaries, args.seeds)
    print(out)
    if args.json is not None:
        from graphmatic_pl.data.storage import write_json
        from graphmatic_pl.experiments.runner import environment

        write_json({"command": shlex.join(["python", "studies/variants.py", *(sys.argv[1:] if argv is None else argv)]),
                    "environment": environment(), "seeds": args.seeds, "runs": results, "spread": summaries},
                   args.json)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
