# Step 1 (class learning) on stacking in symbolic mode (ground-truth attributes); the model's defaults.
# Data: daft-data generate stacking --image-size 32 --num-blocks 1 --episodes 200 --steps 10 --seed 10 --out datasets/stacking_step1.h5
trainer:
  max_steps: 1500
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args: {save_dir: outputs/worldmodel, name: stacking_step1}
  callbacks:
    - class_path: worldmodel.training.progress.ProgressLines  # first: --trainer.callbacks.init_args.X sets the last one
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: outputs/worldmodel/stacking_step1/checkpoints, save_last: true}
model:
  class_path: worldmodel.training.modules.ClassLearning
data:
  train_path: datasets/stacking_step1.h5
  window: 1         # the model is Markov: one-step windows train fastest
  eval_window: 10   # validation open-loop error over 10 steps
  batch_size: 256
