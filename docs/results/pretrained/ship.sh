#!/usr/bin/env bash
# Issue #37: the shipped set from the long recipe, from a clean checkout. Each step is skipped
# when its output exists and every training resumes from its checkpoint, so the script can be
# stopped and run again, across sittings (runs/ must survive between them).
#   0. runs carried over from an earlier sitting (sittings/ here) restored into $OUT;
#   1. the demo's dataset (`sim generate`, seed 0; split seed 0) in $OUT/demo/data; the held-out
#      worlds of ../correlation/ ($HELDOUT, made by its run.sh);
#   2. per seed of SEEDS: the pose-pretrained encoder ($ENCODER_STEPS steps) and the world model
#      on it (1 300 steps) with their offline evaluations (../correlation/run.sh, arm
#      correlation-soft), and the world model's arrival rule as the demo calibrates it;
#   3. the seed is chosen in training worlds, never on the benchmark's episodes: each seed's
#      planner + reflex on 200 episodes of training worlds 0-9 (episode seed 1, the benchmark's
#      rules, what `calibrate arrival --on episodes` rolls out; $OUT/selection-sN/); most successes
#      wins, a tie goes to the lower PE on the demo's test samples (choose_seed.py → $OUT/selection.json);
#   4. the chosen seed's encoder and world model copied into $OUT/demo (paths rewritten), then the
#      demo's later stages on them (`lwmnav demo --steps-only true` skips what is trained); with
#      EARLY_SEED=N before the choice, which must then name N ($OUT/demo/seed.txt; else it stops);
#   5. the build of the encoder, world model, LWM policy and BC into src/lwmnav/pretrained/;
#   6. NoMaD trained again with the new sim-encoder as its goal encoder, calibrated, built, its
#      benchmark row on the demo's 200 episodes, built again with that row;
#   7. every other seed's planner + reflex on the benchmark's episodes ($OUT/benchmark-sN/; the chosen
#      seed's row is the demo's), so the planner target is read against the selection rule, not one seed;
#   8. the shipped world model on the held-out worlds, and `lwmnav demo --pretrained`.
# Where torch's second thread buys nothing (an AVX2-only EPYC: the same step rate on one thread
# as on two), run it as two one-thread processes (OMP_NUM_THREADS=1): one seed's steps 2-3 with
# STOP_AFTER=rollouts, WORKERS=1 (and EARLY_SEED=N for its step 4) beside another seed's encoder.
# The knobs below the defaults shrink a run for a smoke test of the script (run it in a worktree:
# the build writes its src/lwmnav/pretrained).
set -euo pipefail
OUT=${OUT:-runs/ship}
SEEDS=${SEEDS:-0 1}
ENCODER_STEPS=${ENCODER_STEPS:-12000}
HELDOUT=${HELDOUT:-runs/loc/heldout}
SIM_PRESET=${SIM_PRESET:-configs/sim/default.yaml}  # the demo's dataset preset (the smoke test: fewer worlds)
SELECT_EPISODES=${SELECT_EPISODES:-200} # training-world episodes per seed for the choice
DEMO_FLAGS=${DEMO_FLAGS:-}              # extra flags of `lwmnav demo` (its later stages)
NOMAD_STEPS=${NOMAD_STEPS:-1000}
PRETRAINED_FLAGS=${PRETRAINED_FLAGS:-}  # extra flags of `lwmnav demo --pretrained`
WORKERS=${WORKERS:-2}                   # rollout processes of the selection (1 beside a training)
STOP_AFTER=${STOP_AFTER:-}              # "rollouts": stop before the choice (a seed's steps 2-3 while another trains)
EARLY_SEED=${EARLY_SEED:-}              # with STOP_AFTER=rollouts: step 4 on this seed before the choice, on an idle core
                                        # while another seed trains; the choice must then name it, or the script stops
HERE="$(cd "$(dirname "$0")" && pwd)"
DATA="$OUT/demo/data"
DEMO="$OUT/demo"
NOMAD="$OUT/nomad"
mkdir -p "$OUT"
source "$HERE/../correlation/timed.sh"

# 0. training runs carried over from an earlier sitting (sittings/, committed: runs/ does not
#    survive a lost machine); their configs name runs/ship, rewritten to $OUT
for carried in "$HERE"/sittings/*/; do
  [ -d "$carried" ] || continue
  run="$OUT/$(basename "$carried")"
  [ -e "$run" ] || lwmnav runs copy "$carried" "$run" --rename "runs/ship=$OUT"
done

# 1. the demo's dataset, as its first two stages make it
if [ ! -f "$DATA/splits/test.txt" ]; then
  timed "dataset" lwmnav sim generate --config "$SIM_PRESET" --seed 0 --out "$DATA"
  lwmnav data check "$DATA"
  lwmnav data split --dataset "$DATA" --seed 0
fi

# 2. encoders and world models, their offline evaluations, the world models' arrival rules
for seed in $SEEDS; do
  STAGES="encoder wm" ARMS=correlation-soft SEEDS=$seed OUT=$OUT DATA=$DATA HELDOUT=$HELDOUT \
    ENCODER_STEPS=$ENCODER_STEPS bash "$HERE/../correlation/run.sh"
  wm="$OUT/wm-correlation-soft-s$seed"
  [ -f "$wm/arrival.json" ] || lwmnav calibrate arrival --run "$wm" --dataset "$DATA" --seed 0
done

# 3. the seed, chosen in training worlds (one rollout folder per seed: a seed's can run while another trains)
for seed in $SEEDS; do
  [ -f "$OUT/selection-s$seed/nav.json" ] || timed "selection rollouts, training worlds ($SELECT_EPISODES episodes, seed $seed)" \
    lwmnav eval nav --navigators "seed $seed=reflex:planner:$OUT/wm-correlation-soft-s$seed" --held-out false \
      --episodes.count "$SELECT_EPISODES" --episodes.seed 1 --worlds 10 --success.max-steps 80 --maps 0 --workers "$WORKERS" \
      --progress false --out "$OUT/selection-s$seed"
done
if [ "$STOP_AFTER" = rollouts ] && [ -z "$EARLY_SEED" ]; then
  echo "stopped after the selection rollouts of seeds $SEEDS (STOP_AFTER=rollouts)"; exit 0
fi
if [ -n "$EARLY_SEED" ]; then
  [ "$STOP_AFTER" = rollouts ] || { echo "EARLY_SEED runs step 4 before the choice: it needs STOP_AFTER=rollouts" >&2; exit 2; }
  chosen=$EARLY_SEED
  echo "seed $chosen's later stages ahead of the choice (EARLY_SEED; the choice must name it later)"
else
  chosen=$(python "$HERE/choose_seed.py" "$OUT" $SEEDS)
  echo "chosen: seed $chosen"
fi

# 4. the demo's later stages on the chosen seed's models; $DEMO/seed.txt names the seed they ran on,
#    so a demo begun ahead of the choice (EARLY_SEED) on a seed the choice did not name is never kept
if [ -f "$DEMO/seed.txt" ] && [ "$(cat "$DEMO/seed.txt")" != "$chosen" ]; then
  echo "$DEMO holds the later stages of seed $(cat "$DEMO/seed.txt"), the choice is seed $chosen: move its encoder/ wm/" \
       "labels/ policy/ policy-grpo/ bc/ nav/ report.md summary.json seed.txt aside (keep data/) and run again" >&2
  exit 3
fi
echo "$chosen" > "$DEMO/seed.txt"
for part in encoder wm; do
  src="$OUT/$( [ $part = encoder ] && echo enc || echo wm )-correlation-soft-s$chosen"
  # the copies name their own folder and the demo's encoder, as the demo's own stages would
  [ -f "$DEMO/$part/summary.json" ] || lwmnav runs copy "$src" "$DEMO/$part" --overwrite \
    --rename "$OUT/enc-correlation-soft-s$chosen=$DEMO/encoder"
done
[ -f "$DEMO/report.md" ] || timed "demo, later stages" \
  lwmnav demo --out "$DEMO" --encoder-steps "$ENCODER_STEPS" --steps-only true --sim-preset "$SIM_PRESET" $DEMO_FLAGS
if [ -n "$EARLY_SEED" ]; then echo "stopped after seed $chosen's later stages (EARLY_SEED, STOP_AFTER=rollouts)"; exit 0; fi

# 5. the build of four models
# (their recipes name this script: the demo ran only the later stages, on the seed chosen here)
python -m lwmnav.pretrained.build --demo "$DEMO" --nomad "$NOMAD" --only sim-encoder sim-lwm sim-lwm-policy sim-bc \
  --made-by "SEEDS=\"$SEEDS\" ENCODER_STEPS=$ENCODER_STEPS bash docs/results/pretrained/ship.sh (seed $chosen chosen in training worlds: $OUT/selection.json)"

# 6. NoMaD on the new sim-encoder
[ -f "$NOMAD/summary.json" ] || timed "nomad ($NOMAD_STEPS steps)" \
  lwmnav train nomad --config configs/policy/nomad-tiny.yaml --data.dataset "$DATA" --data.mirror 0.5 \
    --model.context.goal-weights src/lwmnav/pretrained/sim-encoder/encoder.safetensors --model.context.goal-kind correlation \
    --model.context.goal-soft-matches true --train.out "$NOMAD" --train.max-steps "$NOMAD_STEPS" --train.max-minutes 0 --train.seed 0 \
    --train.checkpoint-every 200 $( [ -d "$NOMAD/checkpoint" ] && echo --train.resume true )
[ -f "$NOMAD/arrival.json" ] || lwmnav calibrate arrival --run "$NOMAD" --dataset "$DATA"
python -m lwmnav.pretrained.build --demo "$DEMO" --nomad "$NOMAD" --only sim-nomad
# NoMaD's row on the demo's own benchmark (its episodes, worlds and step limit, read from its nav.json)
read -r episodes worlds max_steps < <(python -c 'import json, sys; c = json.load(open(sys.argv[1]))["config"]
print(c["episodes"]["count"], c["worlds"], c["success"]["max_steps"])' "$DEMO/nav/nav.json")
[ -f "$NOMAD/nav/nav.json" ] || timed "nav, shipped NoMaD ($episodes episodes)" \
  lwmnav eval nav --navigators "NoMaD + reflex=reflex:nomad:pretrained/sim-nomad:seed=0" --episodes.count "$episodes" \
    --episodes.seed 0 --worlds "$worlds" --success.max-steps "$max_steps" --maps 0 --workers 2 --progress false --out "$NOMAD/nav"
python -m lwmnav.pretrained.build --demo "$DEMO" --nomad "$NOMAD" --only sim-nomad

# 7. every other seed's planner on the benchmark (the chosen one's row is the demo's own, $DEMO/nav), so
#    the planner target is read against the selection rule and both seeds, not the chosen one alone
for seed in $SEEDS; do
  [ "$seed" = "$chosen" ] && continue
  [ -f "$OUT/benchmark-s$seed/nav.json" ] || timed "nav, seed $seed's planner ($episodes episodes)" \
    lwmnav eval nav --navigators "seed $seed=reflex:planner:$OUT/wm-correlation-soft-s$seed" --episodes.count "$episodes" \
      --episodes.seed 0 --worlds "$worlds" --success.max-steps "$max_steps" --maps 0 --workers 2 --progress false \
      --out "$OUT/benchmark-s$seed"
done

# 8. the shipped world model on held-out worlds; the shipped models' demo
[ -f "$OUT/shipped-sim-lwm-heldout.json" ] || lwmnav eval wm --checkpoint pretrained/sim-lwm --dataset "$HELDOUT" \
  --out "$OUT/shipped-sim-lwm-heldout.json"
[ -f "$OUT/demo-pretrained/report.md" ] || timed "demo --pretrained" lwmnav demo --pretrained true --out "$OUT/demo-pretrained" $PRETRAINED_FLAGS
