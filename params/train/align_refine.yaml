# The refinement expert of `align`: a direct correction of the coarse chunk from the wrist view,
# trained on the contact-critical samples (align, place, push, press) and the recovery episodes.
# The second stage (`make train`), from the first's weights, its statistics fitted again per row:
# facet0 train refinement --dataset data/dataset --config params/train/align_refine.yaml \
#     --init runs/train/align_refine_stage1/checkpoint -o runs/train/align_refine
kind: refinement
model:
  views: [wrist]
  width: 96
  heads: 4
  layers: 2
  channels: [24, 48, 64, 96]
  grid: 3
  coarse_noise: 1.0         # simulated coarse error, in per-row std units (a row-0 std is 7-18 mm)
steps: 8000
batch_size: 32
lr: 3.0e-4
warmup_steps: 300
mixture:
  fundamental: 0.0
  precision: 1.0
  recovery: 0.3
val_every: 500
val_batches: 8
checkpoint_every: 500
seed: 0
threads: 1                 # one torch thread: on 2 shared cores, 2 threads ran 15x slower (bench_learned)
workers: 1
bf16: false
