# RG-N-3-2-32 on a small 3-DOF dataset: generates its data, trains in a few minutes on a 2-core CPU (one-cycle
# over 100 epochs of 144 batches: the 14,400 steps of the schedule study's best horizon), then tests the best
# checkpoint on the extrapolation configuration and prints the metrics beside the baseline (theta = theta_ref).
test_after_fit: true
trainer:
  max_epochs: 100
data:
  family: dof3
  samples_per_config: 20000
  configs: 10
  validation_samples: 10000
  batch_size: 1000
  mode: rg
  connectivity: neighbour
  test_split: extrapolation
model:
  hidden_layers: 2
  hidden_units: 32
  message_size: 6
  max_lr: 0.002
  schedule_epochs: 100
