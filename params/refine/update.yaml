# The policy update of value-guided refinement (facet0_policy/refine/update.py; the paper's Eq. rpt).
weighting: credit      # credit: contact-selective positives with the tag, 1 + lambda c_t; awr: exp(delta / T) weights
contact_weight: 1.0    # lambda of 1 + lambda c_t
awr_temperature: 1.0   # the AWR baseline's temperature on delta_t^(N)
awr_max_weight: 20.0   # the AWR baseline's largest sample weight
guidance_scale: 1.0    # s the refined policy runs at (classifier-free guidance; 0: unguided)
train:                 # TrainConfig fields over the starting checkpoint's own training config
  steps: 1000
  lr: 5.0e-5
  semantic_lr: 5.0e-5
  warmup_steps: 100
  val_every: 250
  checkpoint_every: 250
  tag_probability: 0.5
  target_clip: 10.0   # rollout rows beyond 10 std of the demonstrations' statistics (14 % of action rows) do not train
