# Slot Attention on 64x64 block-stacking renders, the reference small-image setting (object-centric-library's
# variant of Locatello et al. 2020: 32-channel encoder and full-resolution broadcast decoder). GPU size.
#   daft-perception fit --config perception/configs/slot_attention_stacking.yaml
model:
  class_path: perception.SlotAttentionAutoEncoder
  init_args:
    resolution: [64, 64]
    num_slots: 7            # up to 6 blocks + background
    slot_dim: 64
    slot_mlp_dim: 128
    iters: 3
    sequence_reorder: true  # encode_sequence keeps slot k on one object when the iterations exchange slots
    feature_dim: 64
    encoder_channels: [32, 32, 32, 32]
    encoder_kernel: 5
    decoder_channels: [32, 32, 32]
    decoder_kernel: 5
    implicit_grad: true
    learned_init: false
    num_classes: 2          # cube, cylinder
    lr: 0.0004
    warmup_steps: 10000
    decay_rate: 0.5
    decay_steps: 100000
    grad_clip_norm: 1.0
data:
  train_path: datasets/perception/stacking_train.h5
  test_path: datasets/perception/stacking_test.h5
  val_fraction: 0.1
  batch_size: 64
  sequence_length: 5
  num_workers: 4
trainer:
  accelerator: auto
  precision: bf16-mixed
  max_steps: 200000
  val_check_interval: 2000
  default_root_dir: outputs/slot_attention_stacking
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: outputs/slot_attention_stacking
checkpoint:
  dirpath: outputs/slot_attention_stacking/checkpoints
  every_n_train_steps: 2000
