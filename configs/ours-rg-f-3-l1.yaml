# OURS (not a row of the paper): RG-F-3-2-32 with an L1 penalty on its messages (model.message_l1: 0.01, the
# weight of Cranmer et al. 2020 on the mean absolute message), so that few message components carry what phi_v
# needs and a symbolic distillation (python -m graphmatic_pl distill) has few expressions to find. The paper's
# graph, layer sizes and training settings otherwise. See docs/symbolic.md.
data:
  family: dof3
  samples_per_config: 500000
  configs: 10
  validation_samples: 10000
  batch_size: 5000
  mode: rg
  connectivity: full
model:
  hidden_layers: 2
  hidden_units: 32
  message_size: 6
  max_lr: 0.002
  message_l1: 0.01
