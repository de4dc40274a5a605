# Sourced by the results scripts that score a policy run folder with the bumper reflex:
# `score_policy_reflex RUN NAME OUTDIR DATASET` writes OUTDIR/eval_policy.json (offline PE on
# DATASET's test samples) and the closed loop on the standard episodes (seeds 0 and 1) and on
# worlds 10-49, skipping what is there. Needs $L (the lwmnav command) and log().
score_policy_reflex() {
  local run=$1 name=$2 out=$3 data=$4
  local nav="--image-size 64 --max-steps 60 --maps 0"
  mkdir -p $out
  [ -f $out/eval_policy.json ] || $L eval policy --checkpoint $run --dataset $data --seed 0 --out $out/eval_policy.json
  for seed in 0 1; do
    [ -f $out/seed$seed/nav.json ] || { log "$name seed $seed"; $L eval nav $nav --episodes 100 --worlds 10 --seed $seed \
      --navigators "$name + reflex=reflex:policy:$run" --out $out/seed$seed; }
  done
  [ -f $out/worlds10-49/nav.json ] || { log "$name worlds 10-49"; $L eval nav $nav --episodes 200 --worlds 40 --first-world 10 \
    --seed 0 --navigators "$name + reflex=reflex:policy:$run" --out $out/worlds10-49; }
}
