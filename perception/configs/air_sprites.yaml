# AIR on 64x64 sprites (GPU size): full-resolution frames, larger glimpses and networks than the CPU config.
#   daft-perception fit --config perception/configs/air_sprites.yaml
model:
  class_path: perception.AIR
  init_args:
    resolution: [64, 64]
    max_objects: 5
    glimpse_size: 16
    z_what_dim: 32
    encoder_channels: [32, 32, 64, 64]
    code_dim: 256
    hidden_dim: 256
    residual: true
    squash_shift: true        # windows stay on the image (a run without it stuck at one object)
    propose_windows: true     # windows start on the residual's peak (see the CPU config)
    proposal_sigma: 3.0       # pixels, about a third of an object's side at 64x64
    likelihood_std: 0.2
    scale_prior_mean: 0.25    # window side / image side; sprites are ~0.15 of the side
    scale_prior_std: 0.1
    pres_prior_start: 0.3
    pres_prior_end: 0.01
    pres_prior_steps: 10000
    pres_logit_bias: 2.0
    normalise_signal: true
    num_classes: 3          # circle, square, triangle
    lr: 0.001
    baseline_lr: 0.001
    grad_clip_norm: 10.0
data:
  train_path: datasets/air_sprites.h5
  test_path: datasets/air_sprites_test.h5
  val_fraction: 0.1
  batch_size: 64
  sequence_length: 5
  num_workers: 4
trainer:
  accelerator: auto
  max_steps: 100000
  val_check_interval: 1000
  default_root_dir: outputs/air_sprites
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: outputs/air_sprites
checkpoint:
  dirpath: outputs/air_sprites/checkpoints
  every_n_train_steps: 1000
