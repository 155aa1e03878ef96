# Slot Attention on 64x64 sprites, the reference small-image setting (object-centric-library's Multi-dSprites
# variant of Locatello et al. 2020: 32-channel encoder and full-resolution broadcast decoder). GPU size.
#   daft-perception fit --config perception/configs/slot_attention_sprites.yaml
model:
  class_path: perception.SlotAttentionAutoEncoder
  init_args:
    resolution: [64, 64]
    num_slots: 9            # the agent and up to 7 sprites, + background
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
    num_classes: 3          # circle, square, triangle
    lr: 0.0004
    warmup_steps: 10000
    decay_rate: 0.5
    decay_steps: 100000
    grad_clip_norm: 1.0
data:
  train_path: datasets/perception/sprites_train.h5
  test_path: datasets/perception/sprites_test.h5
  val_fraction: 0.1
  batch_size: 64
  sequence_length: 5
  num_workers: 4
trainer:
  accelerator: auto
  precision: bf16-mixed
  max_steps: 200000
  val_check_interval: 2000
  default_root_dir: outputs/slot_attention_sprites
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: outputs/slot_attention_sprites
checkpoint:
  dirpath: outputs/slot_attention_sprites/checkpoints
  every_n_train_steps: 2000
