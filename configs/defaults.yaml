# Read first by every subcommand (fit, validate, test, predict); a config or the command line overrides it.
seed_everything: 0
model:
  # AdamW at the paper's "max. learning rate 0.002" (model.max_lr is the rate of whichever optimizer runs),
  # one-cycle over 200 epochs, then training ends: the best of the schedules compared in docs/training.md.
  # The paper's literal reading (one-cycle over all 1000 epochs): add --config paper-schedule.yaml.
  max_lr: 0.002
  schedule_epochs: 200
  optimizer:
    class_path: torch.optim.AdamW
    init_args:
      weight_decay: 0.01
      fused: true   # one kernel per parameter (torch 2.13: CPU, CUDA, MPS, XPU); false on other accelerators
  lr_scheduler:
    class_path: graphmatic_pl.models.module.OneCycleThenHold
    init_args:
      pct_start: 0.3   # 30 % of the horizon rising from max_lr / 25 to max_lr
trainer:
  max_epochs: 1000
  accelerator: auto
  devices: 1
  log_every_n_steps: 10
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: runs
      name: graphmatic          # replaced by the config file's name
      default_hp_metric: false  # the final metrics are logged as hparam metrics after test
  callbacks:
    - class_path: lightning.pytorch.callbacks.EarlyStopping
      init_args:
        monitor: early_stop/loss
        mode: min
        patience: 10
    # The best epoch by the early-stop loss: best-epoch=E.ckpt (what test, validate and predict use).
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: early_stop/loss
        mode: min
        filename: best-{epoch}
    # The last finished epoch, every epoch: last.ckpt (what a resume starts from). Not save_last=true on the
    # callback above: Lightning 2.6 writes that copy only when a top-k checkpoint is written, i.e. when the
    # early-stop loss improved, so a resume would replay every epoch since the last improvement.
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: null
        filename: last
        save_top_k: 1
        enable_version_counter: false
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
      init_args:
        logging_interval: epoch
    - class_path: graphmatic_pl.metrics.PoseMetrics
      init_args:
        every_n_epochs: 5   # pose errors of the early-stop split; loss and R² are logged every epoch
