# Read before every world-model config (daft-worldmodel fit/validate/test): a config sets only what differs.
seed_everything: 0
trainer:
  check_val_every_n_epoch: 10
  gradient_clip_val: 1.0
  enable_progress_bar: false  # ProgressLines prints a line per validation instead, readable in a log
