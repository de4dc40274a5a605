# tiny-p-correlation with soft matches (`encoder.soft_matches`): each token also carries, for its
# patch in each image and at both scales, the soft-argmax position of its best match in the other
# image (a displacement in patches) and how sharp that match is. Pose-pretrained and trained at
# the demo's budget (1 100 + 1 300 steps, seeds 0-2), its plans are the closest of the three
# early fusions on the demo's test samples (PE 0.777 against 0.807 m for plain correlation and
# 0.895 m for tiny-p) and on held-out worlds (0.807 against 0.836 and 0.930 m)
# (docs/results/correlation/README.md). `lwmnav demo --wm-preset
# configs/wm/tiny-p-correlation-soft.yaml` pretrains its encoder and hands the family to the LWM
# policy and BC.
extends: tiny-p-correlation.yaml
model:
  encoder: {soft_matches: true}
