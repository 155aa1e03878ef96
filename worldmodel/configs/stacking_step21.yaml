# Step 2.1 (action binding) on stacking in symbolic mode, from the step-1 checkpoint.
# Data: daft-data generate stacking --image-size 32 --num-blocks 2-4 --episodes 1000 --steps 10 --seed 11 --out datasets/stacking_train.h5
trainer:
  max_steps: 1500
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args: {save_dir: outputs/worldmodel, name: stacking_step21}
  callbacks:
    - class_path: worldmodel.training.progress.ProgressLines  # first: --trainer.callbacks.init_args.X sets the last one
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: outputs/worldmodel/stacking_step21/checkpoints, save_last: true}
model:
  class_path: worldmodel.training.modules.ActionBindingLearning
  init_args:
    init_from: outputs/worldmodel/stacking_step1/checkpoints/last.ckpt
data:
  train_path: datasets/stacking_train.h5
  window: 1         # the model is Markov: one-step windows train fastest
  eval_window: 10   # validation open-loop error over 10 steps
  batch_size: 256
