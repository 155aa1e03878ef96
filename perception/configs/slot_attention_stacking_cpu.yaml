# Slot Attention on stacking, small enough to train on two CPU cores: frames downsampled to 32x32, a 3x3
# decoder, learnable slot queries (BO-QSA) and implicit differentiation for a stable, fast start.
#   daft-perception fit --config perception/configs/slot_attention_stacking_cpu.yaml
seed_everything: 0
model:
  class_path: perception.SlotAttentionAutoEncoder
  init_args:
    resolution: [32, 32]
    num_slots: 7            # up to 6 blocks + background
    slot_dim: 32
    slot_mlp_dim: 64
    iters: 3
    sequence_reorder: true  # encode_sequence keeps slot k on one object when the iterations exchange slots
    feature_dim: 32
    encoder_channels: [32, 32, 32]
    encoder_kernel: 5
    decoder_channels: [32, 32]
    decoder_kernel: 3
    implicit_grad: true
    learned_init: true
    num_classes: 2          # cube, cylinder
    classifier_hidden: 64
    lr: 0.001
    warmup_steps: 500
    decay_rate: 0.5
    decay_steps: 20000
    grad_clip_norm: 1.0
data:
  train_path: datasets/perception/stacking_train.h5
  test_path: datasets/perception/stacking_test.h5
  resolution: [32, 32]
  val_fraction: 0.1
  batch_size: 32
  sequence_length: 5
  max_val_frames: 256
  num_workers: 0
trainer:
  accelerator: cpu
  max_steps: 20000
  max_time: "00:00:30:00"   # the CPU budget of the issue
  val_check_interval: 100
  check_val_every_n_epoch: null
  default_root_dir: outputs/slot_attention_stacking_cpu
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: outputs/slot_attention_stacking_cpu
checkpoint:
  dirpath: outputs/slot_attention_stacking_cpu/checkpoints
  every_n_train_steps: 100
