# AIR on block stacking, small enough to train on two CPU cores: frames downsampled to 32x32, 4 steps for
# the 2 to 4 blocks, the difference input (DAIR), a learned static background (fixed camera, table).
#   daft-perception fit --config perception/configs/air_stacking_cpu.yaml
model:
  class_path: perception.AIR
  init_args:
    resolution: [32, 32]
    max_objects: 4           # 2 to 4 blocks
    glimpse_size: 10
    z_what_dim: 16
    encoder_channels: [32, 32, 64]
    code_dim: 256
    hidden_dim: 256
    residual: true
    squash_shift: true        # windows stay on the image (a run without it stuck at one object)
    propose_windows: true     # windows start on the residual's peak (without: stuck at 5 objects, or at 0)
    proposal_sigma: 1.5       # pixels, about a third of an object's side at 32x32
    likelihood_std: 0.1       # 0.2 undercounts: val count accuracy 0.20 vs 0.65 after 15 min (seed 0); white blocks on the table are faint
    scale_prior_mean: 0.25    # window side / image side; blocks are ~0.12 of the side
    scale_prior_std: 0.1
    pres_prior_start: 0.3
    pres_prior_end: 0.01
    pres_prior_steps: 3000
    pres_logit_bias: 2.0
    normalise_signal: true
    num_classes: 2          # cube, cylinder
    lr: 0.002
    baseline_lr: 0.002
    grad_clip_norm: 10.0
data:
  train_path: datasets/air_stacking.h5
  test_path: datasets/air_stacking_test.h5
  val_fraction: 0.1
  batch_size: 32
  sequence_length: 5
  max_val_frames: 256
  num_workers: 0
trainer:
  accelerator: cpu
  max_steps: 20000
  max_time: "00:00:45:00"   # 45 minutes on two CPU cores
  val_check_interval: 250
  default_root_dir: outputs/air_stacking_cpu
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: outputs/air_stacking_cpu
checkpoint:
  dirpath: outputs/air_stacking_cpu/checkpoints
  every_n_train_steps: 250
