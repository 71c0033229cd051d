# Ablation: the coarse policy with variant action_only (same data and budget as joint_scratch: align_coarse.yaml from scratch at 6,000 updates).
# facet0 train coarse --dataset data/dataset --config params/train/action_only_coarse.yaml -o runs/train/action_only_coarse
kind: coarse
model:
  variant: action_only
  width: 128
  heads: 4
  prefix_layers: 3
  channels: [24, 48, 64, 96]
  grid: 3
  flow_steps: 10
  lambda_pre: 0.1
steps: 6000
batch_size: 32
lr: 3.0e-4
semantic_lr: 3.0e-4
semantic_every: 5          # 4 action–wrench updates : 1 semantic update
warmup_steps: 300
mixture:                   # the mixture pyramid: each tier's weight shared by its samples
  fundamental: 1.0         # pick, hold, rotate
  precision: 2.0           # align, place, push, press
  recovery: 1.0            # samples of perturbed episodes
val_every: 500
val_batches: 8
checkpoint_every: 500
seed: 0
threads: 1                 # one torch thread: on 2 shared cores, 2 threads ran 15x slower (bench_learned)
workers: 1
bf16: false
