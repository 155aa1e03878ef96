# Baseline: a fully connected graph network (worldmodel.nn.baselines) on the synthetic multi-object data of
# step 2.1, with the same losses and validation metrics as the DAFT steps (architecture: mlp for the MLP baseline).
# Data: daft-worldmodel synthetic --out datasets/synthetic_multi.h5 --objects 2:4 --episodes 300 --seed 1
trainer:
  max_steps: 3500  # as many as steps 2.1 and 2.2 of the comparison benchmark together
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args: {save_dir: outputs/worldmodel, name: synthetic_gnn}
  callbacks:
    - class_path: worldmodel.training.progress.ProgressLines  # first: --trainer.callbacks.init_args.X sets the last one
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: outputs/worldmodel/synthetic_gnn/checkpoints, save_last: true}
model:
  class_path: worldmodel.training.modules.BaselineLearning
  init_args:
    architecture: gnn
data:
  train_path: datasets/synthetic_multi.h5
  window: 1
  eval_window: 10
  batch_size: 256
