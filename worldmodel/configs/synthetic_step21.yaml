# Step 2.1 (action binding) on synthetic multi-object data, from the step-1 checkpoint.
# Data: daft-worldmodel synthetic --out datasets/synthetic_multi.h5 --objects 2:4 --episodes 300 --seed 1
trainer:
  max_steps: 3000  # the binding keeps improving on near-ties (pick points between two objects)
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args: {save_dir: outputs/worldmodel, name: synthetic_step21}
  callbacks:
    - class_path: worldmodel.training.progress.ProgressLines  # first: --trainer.callbacks.init_args.X sets the last one
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: outputs/worldmodel/synthetic_step21/checkpoints, save_last: true}
model:
  class_path: worldmodel.training.modules.ActionBindingLearning
  init_args:
    init_from: outputs/worldmodel/synthetic_step1/checkpoints/last.ckpt
data:
  train_path: datasets/synthetic_multi.h5
  window: 1         # the model is Markov: one-step windows train fastest
  eval_window: 10   # validation open-loop error over 10 steps
  batch_size: 256
