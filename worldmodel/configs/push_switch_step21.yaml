# Step 2.1 (action binding) on Push & Switch in symbolic mode, from the step-1 checkpoint.
# Data: daft-data generate push_switch --push 1,0,2,0 --switch 0,1,0,2 --image-size 32 --episodes 500 --steps 50 --seed 1 --out datasets/push_switch_multi.h5
trainer:
  max_steps: 800
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args: {save_dir: outputs/worldmodel, name: push_switch_step21}
  callbacks:
    - class_path: worldmodel.training.progress.ProgressLines  # first: --trainer.callbacks.init_args.X sets the last one
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: outputs/worldmodel/push_switch_step21/checkpoints, save_last: true}
model:
  class_path: worldmodel.training.modules.ActionBindingLearning
  init_args:
    init_from: outputs/worldmodel/push_switch_step1/checkpoints/last.ckpt
data:
  train_path: datasets/push_switch_multi.h5
  window: 1         # the model is Markov: one-step windows train fastest
  eval_window: 10   # validation open-loop error over 10 steps
  batch_size: 256
