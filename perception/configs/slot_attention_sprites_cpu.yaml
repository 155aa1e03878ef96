# Slot Attention on sprites, small enough to train on two CPU cores: frames downsampled to 32x32 (sprites about
# 5 pixels across), learnable slot queries (BO-QSA) and implicit differentiation for a stable, fast start. The
# decoder broadcasts each slot on an 8x8 grid and upsamples with two stride-2 transposed convolutions (the
# CLEVR decoder of Locatello et al. in small), 0.42 instead of 0.63 s per batch-32 step on one thread. With
# batch 16 (0.2 s per step) 30 minutes give ~7000 steps instead of ~2000.
#   daft-perception fit --config perception/configs/slot_attention_sprites_cpu.yaml
model:
  class_path: perception.SlotAttentionAutoEncoder
  init_args:
    resolution: [32, 32]
    num_slots: 12           # the agent and up to 7 sprites, + background, + 3 spare: 9 slots merge objects
    slot_dim: 32
    slot_mlp_dim: 64
    iters: 3
    sequence_reorder: true  # tracking 0.850 -> 0.894 on three checkpoints (docs/experiments/2026-12-24-slot-attention-tracking.md), masks unchanged
    feature_dim: 32
    encoder_channels: [32, 32, 32]
    encoder_kernel: 5
    decoder_channels: [32, 32]
    decoder_kernel: 5
    decoder_strides: [2, 2]   # broadcast 8x8 -> 16x16 -> 32x32
    implicit_grad: true     # implied by learned_init in training (BO-QSA's straight-through detaches too)
    learned_init: true
    num_classes: 3          # circle, square, triangle
    classifier_hidden: 64
    # The classifier's loss reaches the slots from step 900, once the segmentation has formed (val FG-ARI 0.6 to
    # 0.8 there): otherwise the slots carry too little shape to tell circles from squares (accuracy 0.61 to 0.70).
    # Joint from step 0 keeps the empty-frame plateau; weight 0.03 to 0.3 threw seeds back onto it (docs/experiments/2026-12-24-slot-attention-sprites-cpu.md).
    classifier_joint: true
    classifier_joint_start: 900
    classifier_weight: 0.01
    lr: 0.001
    warmup_steps: 300
    decay_rate: 0.5
    decay_steps: 4000       # with warm-up 300: peak FG-ARI 0.91 vs 0.88 with 500 and 20000 (10-min probes)
    grad_clip_norm: 1.0
data:
  train_path: datasets/perception/sprites_train.h5
  test_path: datasets/perception/sprites_test.h5
  # Nearest keeps each pixel one object's colour, as the masks are resized. Area blends the borders (65% of a
  # 5-pixel sprite) with the black background, and one background slot takes them. 15-min probes, bf16, seeds
  # 0 / 2, final val FG-ARI 0.84 / 0.79 against 0.72 / 0.68 for area at the same step (5700).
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
  val_check_interval: 300   # ~75 s of training between validations
  default_root_dir: outputs/slot_attention_sprites_cpu
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: outputs/slot_attention_sprites_cpu
checkpoint:  # at every validation: last.ckpt, and best-step=N.ckpt, the best val FG-ARI so far (FG-ARI can drift after its peak)
  dirpath: outputs/slot_attention_sprites_cpu/checkpoints
  monitor: val/fg_ari
  mode: max
  save_top_k: 1
  filename: "best-{step}"
  auto_insert_metric_name: true
