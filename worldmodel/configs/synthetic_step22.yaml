# Step 2.2 (interactions and latent parameters) on synthetic multi-object data, from the step-2.1 checkpoint;
# the model's defaults. Steps 1 and 2.1 first, on the same world (same --world-seed and --theta --interactions):
#   daft-worldmodel synthetic --theta --interactions --out datasets/synthetic_inter_single.h5 --objects 1 --episodes 300 --seed 0
#   daft-worldmodel synthetic --theta --interactions --out datasets/synthetic_inter_multi.h5 --objects 2:4 --episodes 300 --seed 1
#   daft-worldmodel fit --config worldmodel/configs/synthetic_step1.yaml --data.train_path datasets/synthetic_inter_single.h5
#   daft-worldmodel fit --config worldmodel/configs/synthetic_step21.yaml --data.train_path datasets/synthetic_inter_multi.h5
# then this config's file, 300 scenes of two episodes (each window's theta comes from the other episode of its scene):
#   daft-worldmodel synthetic --theta --interactions --out datasets/synthetic_inter_scenes.h5 --objects 2:4 --episodes 600 \
#       --seed 1 --episodes-per-scene 2
trainer:
  max_steps: 3000
  check_val_every_n_epoch: 5
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args: {save_dir: outputs/worldmodel, name: synthetic_step22}
  callbacks:
    - class_path: worldmodel.training.progress.ProgressLines  # first: --trainer.callbacks.init_args.X sets the last one
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: outputs/worldmodel/synthetic_step22/checkpoints, save_last: true}
model:
  class_path: worldmodel.training.interactions.InteractionLearning
  init_args:
    init_from: outputs/worldmodel/synthetic_step21/checkpoints/last.ckpt
data:
  train_path: datasets/synthetic_inter_scenes.h5
  theta_context: true  # theta from another episode of the scene: it holds the parameters, none of the window's contacts
  window: 8         # the encoders need a trajectory: the posterior reads the future, theta the other transitions
  eval_window: 10   # validation open-loop error over 10 steps (edges from the prior)
  batch_size: 64
  contacts: true    # interaction-edge F1 against the true contacts in validation
