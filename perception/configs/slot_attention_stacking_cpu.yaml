# Slot Attention on stacking, small enough to train on two CPU cores: the sprites CPU config's architecture and
# schedule on 32x32 frames of the stacking scene (a block is ~4 pixels across). Results: perception/README.md.
#   daft-perception fit --config perception/configs/slot_attention_stacking_cpu.yaml
model:
  class_path: perception.SlotAttentionAutoEncoder
  init_args:
    resolution: [32, 32]
    num_slots: 10           # up to 6 blocks + background + 3 spare (spare slots keep objects apart on sprites)
    slot_dim: 32
    slot_mlp_dim: 64
    iters: 3
    sequence_reorder: true  # encode_sequence keeps slot k on one object when the iterations exchange slots
    feature_dim: 32
    encoder_channels: [32, 32, 32]
    encoder_kernel: 5
    decoder_channels: [32, 32]
    decoder_kernel: 5
    decoder_strides: [2, 2]   # broadcast 8x8 -> 16x16 -> 32x32
    implicit_grad: true
    learned_init: true
    num_classes: 2          # cube, cylinder
    classifier_hidden: 64
    classifier_joint: true
    classifier_joint_start: 900
    classifier_weight: 0.01
    lr: 0.001
    warmup_steps: 300
    decay_rate: 0.5
    decay_steps: 4000
    grad_clip_norm: 1.0
data:
  train_path: datasets/perception/stacking_train.h5
  test_path: datasets/perception/stacking_test.h5
  image_interpolation: nearest-exact
  val_fraction: 0.1
  batch_size: 16
  sequence_length: 5
  max_val_frames: 256
  num_workers: 0
trainer:
  accelerator: cpu
  max_steps: 20000
  max_time: "00:00:30:00"   # 30 minutes on two CPU cores
  val_check_interval: 300
  default_root_dir: outputs/slot_attention_stacking_cpu
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: outputs/slot_attention_stacking_cpu
checkpoint:  # at every validation: last.ckpt, and best-step=N.ckpt, the best val FG-ARI so far
  dirpath: outputs/slot_attention_stacking_cpu/checkpoints
  monitor: val/fg_ari
  mode: max
  save_top_k: 1
  filename: "best-{step}"
  auto_insert_metric_name: true
