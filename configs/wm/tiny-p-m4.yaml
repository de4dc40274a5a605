# tiny-p with M = 4 sequences per sample (the ground truth and 3 counterfactuals) instead of
# 16. At equal steps M = 4 plans as well as M = 16 (ablation.md, Table 3: PE 0.826 against
# 0.823 m at 800 steps) for 0.4x the time per step, and the CPU world model is compute-bound:
# in the demo's wall time it takes 2 900 steps instead of 1 300. That gave PE 0.898 against
# 0.930 m, event-head AUROC 0.923 against 0.853, and the planner with the reflex 55.5 against
# 48.5 % over the 200 standard episodes (62 against 60 % on worlds 10-49). The LWM policy
# trained on its labels and GRPO-tuned in it navigated worse (48.5 against 55.0 %; 48 against
# 59.5 %), so the demo keeps tiny-p (docs/results/m4-world-model/README.md). Train it with
# `lwmnav train wm --config configs/wm/tiny-p-m4.yaml --train.max-steps 2900 ...`.
extends: tiny-p.yaml
data:
  counterfactuals: 3
