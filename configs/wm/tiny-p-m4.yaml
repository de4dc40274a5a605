# The demo's world model: tiny-p with M = 4 sequences per sample (the ground truth and 3
# counterfactuals) instead of 16. At equal steps M = 4 plans as well as M = 16 (ablation.md,
# Table 3: PE 0.826 against 0.823 m at 800 steps) for 0.4x the time per step, and the CPU
# world model is compute-bound, so the demo spends the same wall time on 2.2x the steps: 2 900
# steps of M = 4 against 1 300 of M = 16 gave PE 0.898 against 0.930 m, ACC3 58.3 against
# 56.5 %, event-head AUROC 0.923 against 0.853, and the planner with the reflex 55.5 against
# 48.5 % over the 200 standard episodes (docs/results/contacts.md).
extends: tiny-p.yaml
data:
  counterfactuals: 3
