# RG-N-3-2-32 on a small 3-DOF dataset: generates its data, trains to early stopping in a few minutes on a
# 2-core CPU, then tests the best checkpoint on the extrapolation configuration and prints the metrics.
test_after_fit: true
trainer:
  max_epochs: 300
  callbacks:
    # As in defaults.yaml, but an epoch only counts as an improvement if the early-stop loss drops by
    # more than 1e-5 rad^2: the one-cycle schedule's long tail then ends the run by early stopping.
    - class_path: lightning.pytorch.callbacks.EarlyStopping
      init_args: {monitor: early_stop/loss, mode: min, patience: 10, min_delta: 1.0e-5}
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {monitor: early_stop/loss, mode: min, filename: "best-{epoch}", save_last: true}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
      init_args: {logging_interval: epoch}
    - class_path: graphmatic_pl.metrics.PoseMetrics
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
