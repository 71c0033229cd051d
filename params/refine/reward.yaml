# The step reward of value-guided refinement (facet0_policy/refine/reward.py; the paper's Eq. reward):
#   r_t = Omega_t (1 + beta [1 - dt / T_max]_+) - alpha [|F| / f_max - 1]_+
alpha: 1.0        # per step, per unit of normalised force above the sub-goal's f_max
beta: 0.5         # the bonus for completing a sub-goal at once, falling to 0 at its T_max
t_max_s:          # s per sub-goal verb: about twice the scripted expert's 90th percentile over 20 held-out
  pick: 10.0      # trials per task (RAM's press, the longest, takes 17.4 s)
  hold: 6.0
  rotate: 4.0
  align: 15.0
  place: 5.0
  push: 20.0
  press: 35.0
