# tiny-p with its early fusion through a correlation volume (`encoder.kind correlation`): one conv
# stem encodes the observation and the goal apart and every observation patch is compared with
# every goal patch, as FlowNetC and RAFT match two images. Pose-pretrained and trained at the
# demo's budget (1 100 + 1 300 steps, seeds 0-2) it plans better than tiny-p on the demo's test
# samples and on held-out worlds (docs/results/correlation/README.md). Its encoder is pretrained
# by the same command as tiny-p's with `--encoder.kind correlation`; `lwmnav demo --wm-preset
# configs/wm/tiny-p-correlation.yaml` does both and hands the family to the LWM policy and BC.
extends: tiny-p.yaml
model:
  encoder: {kind: correlation}
