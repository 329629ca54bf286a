# Scale `cpu` of `reproduce`, 3-DOF rows: the paper's data size (500,000 samples per configuration, as the row's
# config), the one-cycle schedule over 20 epochs (14,400 steps, the step count of the schedule study's best
# horizon, docs/training.md), phi_e in float32 (the default when the committed grid ran). Read after the row's
# config: `fit --config rg-n-3-2-32 --config scales/cpu-dof3.yaml`.
model:
  schedule_epochs: 20
  message_precision: "32"
trainer:
  max_epochs: 20
  enable_progress_bar: false
