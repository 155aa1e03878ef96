# Step 1 (class learning) on sprites in symbolic mode (ground-truth attributes).
# Data: the fewest-object sprites file you have (see worldmodel/README.md).
seed_everything: 0
trainer:
  max_epochs: 100
  check_val_every_n_epoch: 10
  gradient_clip_val: 1.0
  enable_progress_bar: false
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args: {save_dir: outputs/worldmodel, name: sprites_step1}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: outputs/worldmodel/sprites_step1/checkpoints, save_last: true}
model:
  class_path: worldmodel.training.ClassLearning
  init_args:
    sparsity_weight: 0.005
    # Measured on the simulator scenes (worldmodel/README.md, 3 seeds): with both, DAFT beats the GNN and MLP
    # baselines on every test split; without, it lost to the GNN. Steps 2.1 and 2.2 inherit both.
    residual: true     # predict each attribute's change: a constant attribute needs only a zero
    self_edges: true   # keep every self edge: an attribute constant in single-object data keeps its value
data:
  train_path: datasets/sprites_step1.h5
  window: 1         # the model is Markov: one-step windows train fastest
  eval_window: 10   # validation open-loop error over 10 steps
  batch_size: 256
