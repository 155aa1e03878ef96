# Step 2.2 (interactions and latent parameters) on synthetic multi-object data, from the step-2.1 checkpoint.
# Steps 1 and 2.1 first, on the same world (same --world-seed, with the same --theta --interactions flags):
#   daft-worldmodel synthetic --theta --interactions --out datasets/synthetic_inter_single.h5 --objects 1 --episodes 300 --seed 0
#   daft-worldmodel synthetic --theta --interactions --out datasets/synthetic_inter_multi.h5 --objects 2:4 --episodes 300 --seed 1
#   (step 1 on the single-object file, step 2.1 on the multi-object one), then this config's file, 300 scenes of two
#   episodes (each window's theta comes from the other episode of its scene):
#   daft-worldmodel synthetic --theta --interactions --out datasets/synthetic_inter_scenes.h5 --objects 2:4 --episodes 600 \
#       --seed 1 --episodes-per-scene 2
# theta_context, effect_masks and 3000 steps as in the step-2.2 benchmark, which meets the synthetic bars in 5 of 5
# seeds with them (worldmodel/README.md).
seed_everything: 0
trainer:
  max_steps: 3000
  check_val_every_n_epoch: 5
  gradient_clip_val: 1.0
  enable_progress_bar: false
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args: {save_dir: outputs/worldmodel, name: synthetic_step22}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: outputs/worldmodel/synthetic_step22/checkpoints, save_last: true}
model:
  class_path: worldmodel.training_interactions.InteractionLearning
  init_args:
    init_from: outputs/worldmodel/synthetic_step2/checkpoints/last.ckpt
    edge_estimator: counterfactual  # or relaxed: dNRI's Gumbel-sigmoid edges (their edges die on sparse contacts)
    edge_weight: 0.03      # nats an interaction edge must save its receiver per step
    effect_masks: expected # edges scored under the masks' probabilities: under hard ones a weak pattern entry closes for good
    prior_fit: posterior   # or regression, the earlier fit (edge F1 0.50 / 0.38 against 0.92 / 0.94 on two benchmark seeds)
    kl_weight: 0.9         # paper (relaxed only)
    sparsity_weight: 0.005 # per edge, per object-step (the paper's 0.2 is for a loss summed over a batch)
data:
  train_path: datasets/synthetic_inter_scenes.h5
  theta_context: true  # theta from another episode of the scene: it holds the parameters, none of the window's contacts
  window: 8         # the encoders need a trajectory: the posterior reads the future, theta the other transitions
  eval_window: 10   # validation open-loop error over 10 steps (edges from the prior)
  batch_size: 64
  contacts: true    # interaction-edge F1 against the true contacts in validation
