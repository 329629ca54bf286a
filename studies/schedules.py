"""Which learning-rate schedule: RG-N-3-2-32 and DE-F-3-2-32 under several schedules, the same seeds.

The paper gives only "max. learning rate 0.002" and "training duration 1000 epochs" with early stopping
after 10 epochs. Every run here: ``dof3`` at a tenth of the paper's data (10 configurations x
``--samples``), the paper's batch 5000, up to 1000 epochs, early stopping with patience 10, seeds fixed;
only the schedule differs:

* ``one_cycle_1000``: one-cycle over all 1000 epochs (the literal reading: 300 epochs of warm-up;
  ``--model.schedule_epochs null``, as ``configs/paper-schedule.yaml``);
* ``one_cycle_<H>``: one-cycle over H epochs (``--model.schedule_epochs H``), then training ends;
* ``constant``: 0.002 throughout (``--model.lr_scheduler null``);
* ``plateau``: 0.002, halved after 3 epochs without improvement of the early-stop loss (torch's
  ``ReduceLROnPlateau``, which the module points at ``early_stop/loss``).

The one-cycle schedule and AdamW come from ``configs/defaults.yaml``; ``SCHEDULES`` overrides only what differs.

Prints a markdown table: best early-stop loss, epochs run, fit wall time, R² and position error on the
validation split.

    python studies/schedules.py --samples 50000
"""

from __future__ import annotations

import argparse
import sys

try:
    from studies._runs import fit_and_test
except ImportError:  # run as a script
    from _runs import fit_and_test

SCHEDULES = {
    "one_cycle_1000": ["--model.schedule_epochs=null"],
    "one_cycle_200": ["--model.schedule_epochs=200"],
    "one_cycle_50": ["--model.schedule_epochs=50"],
    "constant": ["--model.lr_scheduler=null"],
    "plateau": ["--model.lr_scheduler=torch.optim.lr_scheduler.ReduceLROnPlateau", "--model.lr_scheduler.factor=0.5",
                "--model.lr_scheduler.patience=3"],
}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=50_000, help="samples per configuration")
    parser.add_argument("--schedules", nargs="+", default=list(SCHEDULES), choices=list(SCHEDULES))
    parser.add_argument("--variants", nargs="+", default=["rg-n-3-2-32", "de-f-3-2-32"])
    args = parser.parse_args(argv)
    rows = []
    for variant in args.variants:
        for schedule in args.schedules:
            overrides = [f"--data.samples_per_config={args.samples}", "--trainer.max_epochs=1000",
                         *SCHEDULES[schedule]]
            result = fit_and_test("schedules", f"{variant}-{schedule}", variant, overrides, ("validation",))
            rows.append((variant, schedule, result))
            print(f"{variant} {schedule}: {result['epochs_run']} epochs, loss {result['best_early_stop_loss']:.5f}",
                  file=sys.stderr, flush=True)
    print("| variant | schedule | best early-stop loss (rad²) | epochs run | fit time (s) | R² validation "
          "| position error validation (cm) |")
    print("|---|---|---|---|---|---|---|")
    for variant, schedule, r in rows:
        print(f"| {variant.upper()} | `{schedule}` | {r['best_early_stop_loss']:.5f} | {r['epochs_run']} "
              f"| {r['fit_seconds']:.0f} | {r['validation']['r2']:.4f} | {r['validation']['pos_err_cm_mean']:.2f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
