# Step 2.2 (interactions and latent parameters) on stacking in symbolic mode, from the step-2.1 checkpoint: the
# step-2.2 recipe of the world model that `make demo` plans with (edge effects scored under the hard masks).
# Data: the step-2.1 file (daft-data generate stacking --image-size 32 --num-blocks 2-4 --episodes 1000 --steps 10
#   --seed 11 --out datasets/stacking_train.h5).
# Options beyond the paper for this scene, off here: action_encoders, pair_messages, refine_templates
# (worldmodel/README.md; measured in docs/experiments/2026-12-24-stacking-landing-and-action-encoders.md).
trainer:
  max_steps: 1500
  check_val_every_n_epoch: 5
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args: {save_dir: outputs/worldmodel, name: stacking_step22}
  callbacks:
    - class_path: worldmodel.training.progress.ProgressLines  # first: --trainer.callbacks.init_args.X sets the last one
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: outputs/worldmodel/stacking_step22/checkpoints, save_last: true}
model:
  class_path: worldmodel.training.interactions.InteractionLearning
  init_args:
    init_from: outputs/worldmodel/stacking_step21/checkpoints/last.ckpt
    effect_masks: hard
data:
  train_path: datasets/stacking_train.h5
  window: 8         # the encoders need a trajectory: the posterior reads the future, theta the other transitions
  eval_window: 10   # validation open-loop error over 10 steps (edges from the prior)
  batch_size: 64
  contacts: true    # interaction-edge F1 against the true contacts in validation
