# Step 1 (class learning) on synthetic single-object data with known graphs; the model's defaults.
# Data: daft-worldmodel synthetic --out datasets/synthetic_single.h5 --objects 1 --episodes 300 --seed 0
trainer:
  max_steps: 3500
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args: {save_dir: outputs/worldmodel, name: synthetic_step1}
  callbacks:
    - class_path: worldmodel.training.progress.ProgressLines  # first: --trainer.callbacks.init_args.X sets the last one
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: outputs/worldmodel/synthetic_step1/checkpoints, save_last: true}
model:
  class_path: worldmodel.training.modules.ClassLearning
data:
  train_path: datasets/synthetic_single.h5
  window: 1         # the model is Markov: one-step windows train fastest
  eval_window: 10   # validation open-loop error over 10 steps
  batch_size: 256
