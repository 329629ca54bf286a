# lightning.pytorch==2.6.6
seed_everything: 0
trainer:
  accelerator: auto
  strategy: auto
  devices: 1
  num_nodes: 1
  precision: null
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: runs/studies/symbolic_exact
      name: irb120-m6-linear
      version: null
      log_graph: false
      default_hp_metric: false
      prefix: ''
      sub_dir: null
      comment: ''
      purge_step: null
      max_queue: 10
      flush_secs: 120
      filename_suffix: ''
  callbacks:
  - class_path: lightning.pytorch.callbacks.EarlyStopping
    init_args:
      monitor: early_stop/loss
      min_delta: 0.0
      patience: 10
      verbose: false
      mode: min
      strict: true
      check_finite: true
      stopping_threshold: null
      divergence_threshold: null
      check_on_train_epoch_end: null
      log_rank_zero_only: false
  - class_path: lightning.pytorch.callbacks.ModelCheckpoint
    init_args:
      dirpath: null
      filename: best-{epoch}
      monitor: early_stop/loss
      verbose: false
      save_last: null
      save_top_k: 1
      save_on_exception: false
      save_weights_only: false
      mode: min
      auto_insert_metric_name: true
      every_n_train_steps: null
      train_time_interval: null
      every_n_epochs: null
      save_on_train_epoch_end: null
      enable_version_counter: true
  - class_path: lightning.pytorch.callbacks.ModelCheckpoint
    init_args:
      dirpath: null
      filename: last
      monitor: null
      verbose: false
      save_last: null
      save_top_k: 1
      save_on_exception: false
      save_weights_only: false
      mode: min
      auto_insert_metric_name: true
      every_n_train_steps: null
      train_time_interval: null
      every_n_epochs: null
      save_on_train_epoch_end: null
      enable_version_counter: false
  - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    init_args:
      logging_interval: epoch
      log_momentum: false
      log_weight_decay: false
  - class_path: graphmatic_pl.metrics.PoseMetrics
    init_args:
      on_early_stop: true
      every_n_epochs: 5
      write_predictions: true
  fast_dev_run: false
  max_epochs: 60
  min_epochs: null
  max_steps: -1
  min_steps: null
  max_time: null
  limit_train_batches: null
  limit_val_batches: null
  limit_test_batches: null
  limit_predict_batches: null
  overfit_batches: 0.0
  val_check_interval: null
  check_val_every_n_epoch: 1
  num_sanity_val_steps: null
  log_every_n_steps: 10
  enable_checkpointing: null
  enable_progress_bar: false
  enable_model_summary: null
  accumulate_grad_batches: 1
  gradient_clip_val: null
  gradient_clip_algorithm: null
  deterministic: null
  benchmark: null
  inference_mode: true
  use_distributed_sampler: true
  profiler: null
  detect_anomaly: false
  barebones: false
  plugins: null
  sync_batchnorm: false
  reload_dataloaders_every_n_epochs: 0
  default_root_dir: null
  enable_autolog_hparams: true
  model_registry: null
model:
  hidden_layers: 2
  hidden_units: 64
  message_size: 6
  max_lr: 0.002
  schedule_epochs: 60
  optimizer:
    class_path: torch.optim.AdamW
    init_args:
      betas:
      - 0.9
      - 0.999
      eps: 1.0e-08
      weight_decay: 0.01
      amsgrad: false
      maximize: false
      foreach: null
      capturable: false
      differentiable: false
      fused: true
  lr_scheduler:
    class_path: graphmatic_pl.models.module.OneCycleThenHold
    init_args:
      pct_start: 0.3
      anneal_strategy: cos
      cycle_momentum: true
      base_momentum: 0.85
      max_momentum: 0.95
      div_factor: 25.0
      final_div_factor: 10000.0
      three_phase: false
      last_epoch: -1
  compile: false
  message_precision: auto
  gemm: auto
  chunk_rows: null
  target: sincos
  head: single
  hypotheses: 1
  flow_passes: null
  flow_transforms: 3
  flow_hidden: 64
  balance_solutions: false
  rounds: 1
  round_loss: every
  accept_if_better: null
  message_rounds: 1
  share_rounds: true
  state_channels: 8
  angle_loss: 1.0
  pose_loss: 1.0
  message_l1: 0.0
  message_kl: 0.0
  message_pose: false
  message_lengths: linear
data:
  family: benchmarks/families/irb120-one-branch.yaml
  root: data
  samples_per_config: 50000
  configs: 10
  validation_samples: 10000
  validation_configs: 10
  seed: 0
  length_sampling: null
  batch_size: 1000
  mode: de
  connectivity: full
  edge_features: pair
  orientation: matrix
  feedback: false
  early_stop_fraction: 0.2
  split_seed: 0
  ref_range_deg: 10.0
  ref_seed: 0
  test_split: extrapolation
  eval_batch_size: null
  workers: 1
test_after_fit: true
distilled: null
composed: false
ckpt_path: null
weights_only: null
