# The Action–Wrench critic's training on a round's rollouts (facet0_policy/refine/value.py).
steps: 3000          # updates
batch_size: 128      # transitions per update
lr: 3.0e-4
gamma: 0.99          # per decision (every `stride` ticks)
target_rate: 0.01    # Polyak rate of the target critic per update
aux_weight: 0.5      # the four auxiliary heads (next wrench, contact intensity, progress, success ranking)
width: 256
atoms: 51
v_min: -5.0          # the return's support: a chain of 5 sub-goals earns at most 5 (1 + beta)
v_max: 15.0
read_wrench: true    # false: the baseline critic of vision and state only (facet0 refine --variant vision-critic)
stride: 3            # accepted 15 Hz ticks between decisions (5 Hz, the coarse policy's pace)
proposals: 1         # K proposals per decision that V averages; 1: the proposal the cell executes (noise 0)
seed: 0
