# The paper's schedule read literally: one-cycle over all of trainer.max_epochs (1000 epochs: 300 of warm-up).
# Use after a row's config: fit --config rg-n-3-2-32 --config paper-schedule.yaml (docs/training.md).
model:
  lr_schedule: one_cycle
  schedule_epochs: null
