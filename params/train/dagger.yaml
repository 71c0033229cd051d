# The fine-tune of each `facet0 dagger` round: the student's own training config (its checkpoint's) with these fields
# replaced (`--train-config` names another file of TrainConfig fields; `--steps` sets the updates).
lr: 1.0e-4            # a fine-tune from trained weights: a third of the first training's rate
warmup_steps: 100
threads: 2            # a round's fine-tune runs alone on the machine (2 cores)
target_clip: 20.0     # rows beyond 20 std train nothing: a student's tilted wrist drew pick labels at 400-1000 std of
                      # the pick's own rotation spread (per-verb stats), and the fine-tune's loss ran at 78, not 0.5
