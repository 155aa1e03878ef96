# Step 1 (class learning) on Push & Switch in symbolic mode (ground-truth attributes); the model's defaults.
# Data: daft-data generate push_switch --push 1,0 --switch 0,1 --image-size 32 --episodes 400 --steps 100 --seed 0 --out datasets/push_switch_step1.h5
trainer:
  max_steps: 1500
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args: {save_dir: outputs/worldmodel, name: push_switch_step1}
  callbacks:
    - class_path: worldmodel.training.progress.ProgressLines  # first: --trainer.callbacks.init_args.X sets the last one
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: outputs/worldmodel/push_switch_step1/checkpoints, save_last: true}
model:
  class_path: worldmodel.training.modules.ClassLearning
data:
  train_path: datasets/push_switch_step1.h5
  window: 1         # the model is Markov: one-step windows train fastest
  eval_window: 10   # validation open-loop error over 10 steps
  batch_size: 256
