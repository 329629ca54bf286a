# The paper's schedule read literally: one-cycle over all of trainer.max_epochs (1000 epochs: 300 of warm-up).
# Use after a row's config: fit --config rg-n-3-2-32 --config paper-schedule.yaml (docs/training.md).
model:
  schedule_epochs: null   # the one-cycle spans the whole fit
  lr_scheduler:
    class_path: graphmatic_pl.models.module.OneCycleThenHold
    init_args:
      pct_start: 0.3
