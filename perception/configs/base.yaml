# Read before every perception config (daft-perception fit/validate/test): a config sets only what differs.
seed_everything: 0
trainer:
  check_val_every_n_epoch: null  # validate every trainer.val_check_interval steps, not per epoch
