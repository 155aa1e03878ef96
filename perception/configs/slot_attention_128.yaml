# The reference 128x128 object-discovery setting of Locatello et al. 2020 (CLEVR6): 64-channel encoder at full
# resolution, 8x8 broadcast and four stride-2 transposed convolutions, 7 slots, batch 64. GPU size.
# Generate 128x128 stacking scenes with `daft-data generate stacking --image-size 128 ...`.
#   daft-perception fit --config perception/configs/slot_attention_128.yaml
model:
  class_path: perception.SlotAttentionAutoEncoder
  init_args:
    resolution: [128, 128]
    num_slots: 7
    slot_dim: 64
    slot_mlp_dim: 128
    iters: 3
    sequence_reorder: true  # encode_sequence keeps slot k on one object when the iterations exchange slots
    feature_dim: 64
    encoder_channels: [64, 64, 64, 64]
    encoder_kernel: 5
    decoder_channels: [64, 64, 64, 64, 64]
    decoder_strides: [2, 2, 2, 2, 1]    # 8x8 broadcast -> 128x128
    decoder_kernel: 5
    implicit_grad: false
    learned_init: false
    num_classes: 2
    lr: 0.0004
    warmup_steps: 10000
    decay_rate: 0.5
    decay_steps: 100000
data:
  train_path: datasets/stacking128_train.h5
  test_path: datasets/stacking128_test.h5
  val_fraction: 0.1
  batch_size: 64
  sequence_length: 5
  num_workers: 4
trainer:
  accelerator: auto
  precision: bf16-mixed
  max_steps: 500000
  val_check_interval: 5000
  default_root_dir: outputs/slot_attention_128
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: outputs/slot_attention_128
checkpoint:
  dirpath: outputs/slot_attention_128/checkpoints
  every_n_train_steps: 5000
