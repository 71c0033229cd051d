# The privileged-state student (`--policy state`, issue #24 section 5): the coarse action–wrench policy with one
# token per group of the privileged scene features (facet0_policy.interface.scene) in place of the views, trained
# on the expert's plan for each tick (a dataset built with `--labels plan`). An upper bound for the image policy:
# it separates the demonstrations' and the execution's faults from the views'. Never the default policy.
# facet0 train coarse --dataset data/dataset --config params/train/state_coarse.yaml -o runs/train/state_coarse
kind: coarse
model:
  variant: joint
  scene_input: privileged
  views: []
  width: 128
  heads: 4
  prefix_layers: 3
  flow_steps: 10
  lambda_pre: 0.1
  chunk_rotation: absolute # relative (R_k R_t^T): rotate's row 0 0.46 deg open loop, not 1.72; worse in closed loop so far (docs/policy.md)
action_target: planned
per_verb_stats: false      # true: the align's and place's rows at their own scale (place row 0 0.02 mm, not 0.31); worse in closed loop so far
steps: 6000
batch_size: 64
lr: 3.0e-4
semantic_lr: 3.0e-4
semantic_every: 0          # the scene tokens carry no language task: no semantic path updates
warmup_steps: 300
mixture:                   # the mixture pyramid: each tier's weight shared by its samples
  fundamental: 1.0         # pick, hold, rotate
  precision: 2.0           # align, place, push, press
  recovery: 1.0            # samples of perturbed episodes
val_every: 500
val_batches: 8
checkpoint_every: 500
seed: 0
threads: 1
workers: 1
bf16: false
