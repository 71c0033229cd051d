# The first stage of the shipped coarse policy of `align` (`make train`): 10,000 updates from scratch with the
# chunk statistics pooled over the rows; align_coarse.yaml then fine-tunes it with per-row statistics.
# facet0 train coarse --dataset data/dataset --config params/train/align_coarse_stage1.yaml -o runs/train/align_coarse_stage1
kind: coarse
model:
  variant: joint
  width: 128
  heads: 4
  prefix_layers: 3
  channels: [24, 48, 64, 96]
  grid: 3
  flow_steps: 10
  lambda_pre: 0.1
steps: 10000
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
per_row_stats: false       # pooled: what the first stage was trained with (docs/policy.md, "How the first training failed")
