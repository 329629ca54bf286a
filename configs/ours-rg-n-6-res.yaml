# OURS (not a row of the paper): RG-N-6-4-35 with an angle-safe target, the wrapped residual theta - theta_ref
# (model.target: residual) instead of theta; everything else as the paper's row. See docs/models.md.
# Paper's settings otherwise: 2,000,000 samples per configuration, batch 5000, up to 1000 epochs (defaults.yaml).
data:
  family: dof6
  samples_per_config: 2000000
  configs: 10
  validation_samples: 10000
  batch_size: 5000
  mode: rg
  connectivity: neighbour
model:
  hidden_layers: 4
  hidden_units: 35
  message_size: 6
  max_lr: 0.002
  target: residual
