# GraphMatic RG-N-3-2-32: a row of the paper's Table I, at the paper's settings
# (500,000 samples per configuration, 10 configurations, batch 5000, up to 1000 epochs,
# early stopping after 10 epochs without improvement; trainer and callbacks in defaults.yaml).
data:
  family: dof3
  samples_per_config: 500000
  configs: 10
  validation_samples: 10000
  batch_size: 5000
  mode: rg
  connectivity: neighbour
model:
  hidden_layers: 2
  hidden_units: 32
  message_size: 6
  max_lr: 0.002
