# Scale `paper` of `reproduce`: every row's bundled config as it is (0.5 M / 1 M / 2 M samples per configuration
# for 3 / 5 / 6 DOF, batch 5000, up to 1000 epochs); only the progress bar is off, as the runs write a log.
trainer:
  enable_progress_bar: false
