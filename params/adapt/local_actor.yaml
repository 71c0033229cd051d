# The local actor of bounded adaptation and its TD3 learner (facet0_policy/adapt/actor.py).
representation_width: 128  # D of h^c: the shipped coarse model's width
facet_width: 32            # the FACET token z_t
embedding_width: 256       # each modality's LN(W x), four concatenated to 1024 (the paper's)
hidden: 70                 # the shared MLP: sized so what adaptation trains (actor + bottleneck) is 6.6 % of what it deploys (+ the coarse model)
critic_hidden: 256         # the twin critics' width (training only)
gamma: 0.98
tau: 0.005
policy_noise: 0.1          # target smoothing, in the box's normalised units
noise_clip: 0.25
policy_delay: 2
lambda_bc: 2.5             # the success-filtered intervention anchor
lambda_pred: 0.1           # the next-wrench head
lr: 3.0e-4
