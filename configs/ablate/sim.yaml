# The paper's Tables 1, 3 and 4 on the embedded simulator's demo dataset, CPU-sized:
#   lwmnav ablate --config configs/ablate/sim.yaml
# Every world-model cell trains 800 steps of batch 16 (≤ 8 min) from seed 0 and is scored on
# the dataset's fixed test sample list; DINO-WM on 100 and NWM on 50 of those samples (a plan
# costs them ~2 s: a 16-step rollout of every candidate, 1280 generated frames), with LWM rows
# on the same samples beside them (evaluation only: the same trained cells).
dataset: runs/demo/data
out: runs/ablate
seed: 0
max_steps: 800
max_minutes: 8
encoders:
  masked: configs/encoder/masked-tiny.yaml        # DINO-WM's frozen encoder, NWM's frame distance
  cross_view: configs/encoder/cross-view-tiny.yaml
  pose: configs/encoder/pose-tiny.yaml
encoder_overrides: {train.max_minutes: 4}
methods:
  - {name: "LWM tiny-p (early fusion)", kind: lwm, config: configs/wm/tiny-p.yaml}
  - {name: "LWM tiny-p, cross-view pretrained encoder", kind: lwm, config: configs/wm/tiny-p.yaml,
     overrides: {model.encoder.weights: "${encoder.cross_view}"}}
  - {name: "LWM tiny-p, pose-pretrained encoder", kind: lwm, config: configs/wm/tiny-p.yaml,
     overrides: {model.encoder.weights: "${encoder.pose}"}}
  - {name: "LWM tiny (goal in the discriminator)", kind: lwm, config: configs/wm/tiny.yaml}
  - {name: "DINO-WM (frozen masked-image encoder)", kind: dino_wm, config: configs/wm/dino-wm-tiny.yaml,
     overrides: {model.encoder.weights: "${encoder.masked}"}, eval_limit: 100}
  - {name: "NWM-small (CDiT, 5 DDIM steps)", kind: nwm, config: configs/wm/nwm-tiny.yaml,
     overrides: {model.distance_encoder.weights: "${encoder.masked}"}, eval_limit: 50}
  - {name: "LWM tiny-p on DINO-WM's 100 samples", kind: lwm, config: configs/wm/tiny-p.yaml, eval_limit: 100}
  - {name: "LWM tiny-p on NWM's 50 samples", kind: lwm, config: configs/wm/tiny-p.yaml, eval_limit: 50}
  - {name: "LWM tiny-p, pose-pretrained, on DINO-WM's 100 samples", kind: lwm, config: configs/wm/tiny-p.yaml,
     overrides: {model.encoder.weights: "${encoder.pose}"}, eval_limit: 100}
  - {name: "LWM tiny-p, pose-pretrained, on NWM's 50 samples", kind: lwm, config: configs/wm/tiny-p.yaml,
     overrides: {model.encoder.weights: "${encoder.pose}"}, eval_limit: 50}
# Tables 3 and 4 start from the pose-pretrained encoder: from scratch, tiny-p is still at
# chance after 800 steps (Table 1's first row), so M and the loss would have nothing to change.
base: configs/wm/tiny-p.yaml
base_overrides: {model.encoder.weights: "${encoder.pose}"}
m_values: [1, 2, 4, 8, 16]
losses: [infonce, contrastive_ranking, mse, mse_log]
