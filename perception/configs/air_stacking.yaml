# AIR on 64x64 block stacking (GPU size): full-resolution frames, a learned static background (fixed camera).
#   daft-perception fit --config perception/configs/air_stacking.yaml
model:
  class_path: perception.AIR
  init_args:
    resolution: [64, 64]
    max_objects: 4           # 2 to 4 blocks
    glimpse_size: 16
    z_what_dim: 32
    encoder_channels: [32, 32, 64, 64]
    code_dim: 256
    hidden_dim: 256
    residual: true
    squash_shift: true        # windows stay on the image (a run without it stuck at one object)
    propose_windows: true     # windows start on the residual's peak (see the CPU config)
    proposal_sigma: 3.0       # pixels, about a third of an object's side at 64x64
    likelihood_std: 0.1       # see air_stacking_cpu.yaml
    scale_prior_mean: 0.25    # window side / image side; blocks are ~0.12 of the side
    scale_prior_std: 0.1
    pres_prior_start: 0.3
    pres_prior_end: 0.01
    pres_prior_steps: 10000
    pres_logit_bias: 2.0
    normalise_signal: true
    num_classes: 2          # cube, cylinder
    lr: 0.001
    baseline_lr: 0.001
    grad_clip_norm: 10.0
data:
  train_path: datasets/air_stacking.h5
  test_path: datasets/air_stacking_test.h5
  val_fraction: 0.1
  batch_size: 64
  sequence_length: 5
  num_workers: 4
trainer:
  accelerator: auto
  max_steps: 100000
  val_check_interval: 1000
  default_root_dir: outputs/air_stacking
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: outputs/air_stacking
checkpoint:
  dirpath: outputs/air_stacking/checkpoints
  every_n_train_steps: 1000
