# Contact-selective credit (facet0_policy/refine/credit.py; the paper's "Contact-Selective Credit").
intensity_window: 3          # data ticks (15 Hz) of the causal average of the wrist wrench's differences
intensity_saturation_n: 5.0  # N (and N·m) per tick of smoothed change that counts as full intensity c_t = 1
contact_threshold: 0.2       # the regime: c_t at or above it is "contact"
credit_horizon: 10           # N of delta_t^(N), ticks (below the chunk's 50 rows)
positive_rate: 0.2           # the share of positive frames b_t, within each regime
