# GraphMatic DE-N-6-4-35: a row of the paper's Table I, at the paper's settings
# (2,000,000 samples per configuration, 10 configurations, batch 5000, up to 1000 epochs,
# early stopping after 10 epochs without improvement; trainer and callbacks in defaults.yaml).
data:
  family: dof6
  samples_per_config: 2000000
  configs: 10
  validation_samples: 10000
  batch_size: 5000
  mode: de
  connectivity: neighbour
model:
  hidden_layers: 4
  hidden_units: 35
  message_size: 6
  max_lr: 0.002
