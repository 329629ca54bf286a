# Scale `cpu` of `reproduce`, 5-DOF rows: 100,000 samples per configuration (1/10 of the paper's), the one-cycle
# schedule over 30 epochs, phi_e in float32 (the default when the committed grid ran). Read after the row's
# config: `fit --config rg-n-5-4-35 --config scales/cpu-dof5.yaml`.
data:
  samples_per_config: 100000
model:
  schedule_epochs: 30
  message_precision: "32"
trainer:
  max_epochs: 30
  enable_progress_bar: false
