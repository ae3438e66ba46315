#!/usr/bin/env bash
# Regenerate docs/results.md's numbers and figures from scratch with the shipped commands.
#
#   scripts/reproduce.sh                 # everything (a day or two on a 2-core machine: 40 groups x 5 seeds, some MADDPG runs fly to the timeouts)
#   SEEDS="0 1" scripts/reproduce.sh     # fewer seeds
#   OUT=runs/repro scripts/reproduce.sh  # where the runs go (default runs/repro)
#   FORMATION_BOUND=0 scripts/reproduce.sh  # without the formation-keeping bound (step 4)
#
# Trainings run two at a time with one torch thread each (`--workers 0`: bit-reproducible for
# a seed). Evaluation seeds (2026) were never used in any tuning (that used 12345); the seed
# shipped per algorithm is picked on a third, validation seed (9001).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/repro}
SEEDS=${SEEDS:-"0 1 2 3 4"}
EVAL_SEED=${EVAL_SEED:-2026}
VAL_SEED=${VAL_SEED:-9001}  # picks the seed to ship (scripts/results.py best_seed); never reported as a result
# Every job below that names no --config trains with configs/paper.toml: the built-in
# defaults until session 42, which now add a local planner's heading to every observation
# (deviation 38; the masac-ca-default group, trained as the README's command trains it).
# The defaults of configs/paper.toml: 3-step targets (`sac.n_step = 3`, session 5), the goal and nearest zone in
# the body frame and an averaged evaluation actor (`sac.policy_avg_tau = 0.001`), both session
# 7, layer-normalised critics (`sac.critic_norm = true`, session 8), and the wingman's collision
# penalty -1500 with the leader's speed and t_go gap in its observation
# (`env.observation = "relative-tgo"`, session 9); docs/model.md deviations 31-35; and t_go's
# closing-speed floor at the slowest speed, 100 m/s (session 22, deviation 9).
# MASAC-CA is trained with the defaults (masac-ca-s*; session 22's t_go floor, see F1 below)
# and ablations, all with the 1 m/s floor they had: the defaults before session 22
# (masac-ca-floor1-s*, session 11's runs), session 8's defaults (masac-ca-s8-s*); session 7's,
# also plain critics (masac-ca-nonorm-s*); session 5-6's, also the paper's observation and the
# live actor (masac-ca-paperobs-s*); the paper as written, that and one-step targets
# (masac-ca-1step-s*); session 7's defaults on 1..5 zones per training episode
# (masac-ca-mixed-s*, configs/mixed-density.toml); twice the wingman's t_go weight
# (masac-ca-dtgo-s*, session 12); the update through torch.compile (masac-ca-compiled-s*,
# session 14: the same update in other rounding; its best seed is shipped as
# runs/reference/masac-ca-compiled). masac-ca+ (its 16-value "relative-plus" observation) is
# trained with the defaults (masac-ca+-s*), as before session 22 (masac-ca+-floor1-s*, session
# 10) and with session 8's, i.e. Table 2's wingman P1 of -500 (masac-ca+-s8-s*). The baselines
# come three times: masac-s* and maddpg-s* as trained before sessions 5-9 (one-step targets,
# the paper's observation, plain critics, the live actor and Table 2's P1; BASELINE_SET=""
# trains them with the defaults); like for like with the defaults, masac-defaults-s* and
# maddpg-defaults-s* (session 23), the ones shipped as runs/reference/masac and
# runs/reference/maddpg (scripts/ship_reference.py); and so before session 22
# (masac-defaults-floor1-s*, session 10; maddpg-defaults-floor1-s*, session 12).
# The SAC groups trained before session 23, but masac-ca-floor1, masac-ca-dtgo and
# masac-ca-compiled, used the autograd update (sac.backward = "autograd"; the fused one, the
# same update in other floating-point rounding, is the default since session 11), so AG keeps
# them bit-for-bit; AG="" retrains them with the default. masac-ca-autograd-s* are
# masac-ca-floor1 with it (session 9's runs). `sac.backward` does not apply to MADDPG.
AG=${AG-"--set sac.backward=autograd"}
# F1 keeps the groups trained before session 22 made t_go's closing-speed floor 100 m/s
# (reward.tgo_speed_floor; docs/model.md deviation 9) at the 1 m/s they were trained with,
# bit-for-bit; F1="" retrains them with the floor.
F1=${F1-"--set reward.tgo_speed_floor=1"}
P500="--set reward.wingman.collision_penalty=-500"
S8="--set env.observation=relative $P500"
S7="$S8 --set sac.critic_norm=false"
PAPER="--set env.observation=paper --set sac.policy_avg_tau=0 --set sac.critic_norm=false $P500"
BASELINE_SET=${BASELINE_SET-"--set sac.n_step=1 $PAPER"}
mkdir -p "$OUT" docs/figures

# 1. Train MASAC-CA, MASAC (baseline reward) and MADDPG, 800 episodes, 1 leader + 1 wingman.
#    A job is "name algo seed extra-options"; masac-ca+ (not in the paper) trains with 2 wingmen.
jobs=()
for seed in $SEEDS; do
  jobs+=("masac-ca masac-ca $seed" "masac-ca+ masac-ca+ $seed --wingmen 2" "masac-defaults masac $seed" "maddpg-defaults maddpg $seed"
         "masac-ca-floor1 masac-ca $seed $F1" "masac-ca-autograd masac-ca $seed $AG $F1" "masac-ca-s8 masac-ca $seed $S8 $AG $F1"
         "masac-ca-nonorm masac-ca $seed $S7 $AG $F1" "masac-ca-paperobs masac-ca $seed $PAPER $AG $F1"
         "masac-ca-1step masac-ca $seed --set sac.n_step=1 $PAPER $AG $F1"
         "masac-ca-mixed masac-ca $seed --config configs/mixed-density.toml $S7 $AG $F1"
         "masac-ca-dtgo masac-ca $seed --set reward.wingman.weights.dtgo=0.006 $F1"
         "masac-ca-compiled masac-ca $seed --set sac.backward=compiled $F1"
         "masac masac $seed $BASELINE_SET $AG $F1" "masac-defaults-floor1 masac $seed $AG $F1" "maddpg maddpg $seed $BASELINE_SET $F1"
         "maddpg-defaults-floor1 maddpg $seed $F1"
         "masac-ca+-floor1 masac-ca+ $seed --wingmen 2 $AG $F1" "masac-ca+-s8 masac-ca+ $seed --wingmen 2 $S8 $AG $F1"
         "masac-ca-shield masac-ca $seed --config configs/shield.toml"  # the geofence shield (not in the paper), session 25
         "masac-ca-plan masac-ca $seed --config configs/planner.toml"  # a planner's heading in the observation (not in the paper), sessions 30-34; 3 wingmen, early wingmen wait
         "masac-ca-plan-ttc masac-ca $seed --config configs/planner.toml --set env.observation=relative-tgo-plan-ttc"  # and its time to a zone ahead (session 34)
         "masac-ca-plan-1200 masac-ca $seed --config configs/planner.toml --set env.observation=relative-tgo-plan-ttc --episodes 1200 --set train.snapshot_every=400"  # trained 1200 episodes (session 35; ships as masac-ca-plan since session 36)
         "masac-ca+-plan masac-ca+ $seed --config configs/planner.toml --set env.observation=relative-tgo-plan-ttc --episodes 1200 --set train.snapshot_every=400"  # masac-ca+ on the planner's layout (session 38)
         "masac-ca+-plan5 masac-ca+ $seed --wingmen 5 --config configs/planner.toml --set env.observation=relative-tgo-plan-ttc --episodes 1200 --set train.snapshot_every=400"  # the same trained with 5 wingmen (session 38)
         "masac-ca+-plan-1600 masac-ca+ $seed --config configs/planner.toml --set env.observation=relative-tgo-plan-ttc --episodes 1600 --set train.snapshot_every=400"  # 1600 episodes (session 38 resumed the 1200-episode runs; constant learning rates, so the same training)
         "masac-ca+-plan-gate masac-ca+ $seed --config configs/planner.toml --set env.observation=relative-tgo-plan-ttc --set reward.slot_zone_gate=true --episodes 1200 --set train.snapshot_every=400"  # no slot pull near a zone (session 38)
         "masac-ca+-plan-slot masac-ca+ $seed --config configs/planner.toml --set env.observation=relative-tgo-plan-ttc --set env.plan_target=slot --episodes 1200 --set train.snapshot_every=400"  # wingmen plan toward their slots (session 39)
         "masac-ca+-plan-clear masac-ca+ $seed --config configs/planner.toml --set env.observation=relative-tgo-plan-ttc --set env.plan_target=slot-clear --episodes 1200 --set train.snapshot_every=400"  # ... while the slot is clear of the zones (session 39)
         "masac-ca+-plan-clear-1600 masac-ca+ $seed --config configs/planner.toml --set env.observation=relative-tgo-plan-ttc --set env.plan_target=slot-clear --episodes 1600 --set train.snapshot_every=400"  # the same to 1600 episodes (session 39 resumed the 1200-episode runs)
         "masac-ca+-plan-track masac-ca+ $seed --config configs/planner.toml --set env.observation=relative-tgo-plan-ttc --set env.plan_target=goal-wait-track --episodes 1200 --set train.snapshot_every=400"  # early wingmen wait on their side of the leader's track (session 39)
         "masac-ca+-plan-hold masac-ca+ $seed --config configs/planner.toml --set env.observation=relative-tgo-plan-ttc --set env.plan_target=goal-wait-hold --episodes 1200 --set train.snapshot_every=400"  # ... on the side they head, held (session 40)
         "masac-ca+-plan-saturate masac-ca+ $seed --config configs/planner.toml --set env.observation=relative-tgo-plan-ttc --set env.plan_saturate=true --episodes 1200 --set train.snapshot_every=400"  # a plan behind reads a full turn to its side (session 40)
         "masac-ca-plan-saturate masac-ca $seed --config configs/planner.toml --set env.observation=relative-tgo-plan-ttc --set env.plan_saturate=true --episodes 1200 --set train.snapshot_every=400"  # the same for masac-ca-plan (session 40)
         "masac-ca+-plan-clear-saturate masac-ca+ $seed --config configs/planner.toml --set env.observation=relative-tgo-plan-ttc --set env.plan_target=slot-clear --set env.plan_saturate=true --episodes 1200 --set train.snapshot_every=400")  # slot-clear trained with the saturated sine (session 41)
done
# train_or_resume RUN WORKERS OPTION...: train RUN, or, where it was already begun (it has a
# checkpoint: reproduce.sh was stopped, or the run is done), resume it to its total, so that no
# half-trained policy is evaluated; a finished run resumes as a no-op in seconds.
train_or_resume() {
  local run=$1 workers=$2; shift 2
  if [ -f "$run/checkpoints/latest.pt" ]; then swarmctl train --workers "$workers" --resume --run "$run" >> "$run.log" 2>&1
  else swarmctl train --workers "$workers" --run "$run" "$@" > "$run.log" 2>&1; fi
}
export -f train_or_resume
printf '%s\n' "${jobs[@]}" | xargs -P 2 -L 1 bash -c '
  cfg=(--config configs/paper.toml); [[ " ${*:3} " == *" --config "* ]] && cfg=()
  OMP_NUM_THREADS=1 train_or_resume "'"$OUT"'/$0-s$2" 0 --algo "$1" --seed "$2" "${cfg[@]}" "${@:3}"'
# The built-in defaults (session 42: MASAC-CA at the paper's settings with the planner's heading
# and time to a zone in every observation), trained by the README's command: two Ray workers
# on both cores, one run at a time.
# masac-ca-default-sat: the same trained with env.plan_saturate (session 43).
# masac-ca-default-mixed: the same with 1..10 zones per training episode (session 44); -mixed5 with 1..5.
for seed in $SEEDS; do
  train_or_resume "$OUT/masac-ca-default-s$seed" 2 --seed "$seed"
  train_or_resume "$OUT/masac-ca-default-sat-s$seed" 2 --seed "$seed" --set env.plan_saturate=true
  train_or_resume "$OUT/masac-ca-default-mixed-s$seed" 2 --seed "$seed" --set env.obstacles_max=10
  # masac-ca-default-mixed5: 1..5 zones, trained in process on one core; -mixed5r the README's way (session 44)
  OMP_NUM_THREADS=1 train_or_resume "$OUT/masac-ca-default-mixed5-s$seed" 0 --seed "$seed" --set env.obstacles_max=5
  train_or_resume "$OUT/masac-ca-default-mixed5r-s$seed" 2 --seed "$seed" --set env.obstacles_max=5
done
# The random policy: a one-episode "run" so its evaluations are stored like the others.
[ -f "$OUT/random/checkpoints/latest.pt" ] || swarmctl train --workers 0 --algo random --episodes 1 --run "$OUT/random" > /dev/null

# 2. Evaluate every run: Table 4 rows (1..5 wingmen), robustness, obstacle-density sweep.
#    evaluate RUN SUFFIX [--set ...]: every evaluation, its label ending in SUFFIX.
#    The README's groups (masac-ca-default*) fly the robustness test with 3 wingmen too, the
#    paper's Figure 9 swarm (session 44); the others with 1, as they were reported.
evaluate() {
  local run=$1 sfx=$2 robust=1; shift 2
  [[ $(basename "$run") == masac-ca-default-* ]] && robust=1,3
  swarmctl eval --run "$run" --wingmen 1..5 --obstacles 1 --episodes 100 --dt 0.1 --seed "$EVAL_SEED" --label "table4$sfx" --json "$@" > /dev/null
  swarmctl eval --run "$run" --wingmen "$robust" --obstacles 10 --perturb-goal --episodes 100 --dt 0.1 --seed "$EVAL_SEED" --label "robust$sfx" --json "$@" > /dev/null
  # the same with the geofence shield (not in the paper, docs/model.md deviation 37), 1 and 3 wingmen (the paper's Figure 9)
  swarmctl eval --run "$run" --wingmen 1,3 --obstacles 10 --perturb-goal --shield 2 --episodes 100 --dt 0.1 --seed "$EVAL_SEED" --label "robust-shield$sfx" --json "$@" > /dev/null
  swarmctl eval --run "$run" --obstacles 1..10 --episodes 100 --dt 1 --seed "$EVAL_SEED" --label "sweep$sfx" --json "$@" > /dev/null
  # the seed to ship is picked on these (session 15), so the reported rows above stay unbiased
  swarmctl eval --run "$run" --wingmen 1..5 --obstacles 1 --episodes 100 --dt 0.1 --seed "$VAL_SEED" --label "validation$sfx" --json "$@" > /dev/null
  # and the robustness test's rows on it (session 36): the pick's score is the mean MSR over all seven rows
  swarmctl eval --run "$run" --wingmen 1,3 --obstacles 10 --perturb-goal --episodes 100 --dt 0.1 --seed "$VAL_SEED" --label "validation-robust$sfx" --json "$@" > /dev/null
}
for run in "$OUT"/*/; do
  run=${run%/}
  evaluate "$run" ""
  # the README's runs flown with env.plan_saturate too: groups masac-ca-default@sat (session 43)
  # and masac-ca-default-mixed@sat, -mixed5@sat, -mixed5r@sat (session 44) in the tables
  case $(basename "$run") in
    masac-ca-default-s[0-9]*|masac-ca-default-mixed*-s[0-9]*) evaluate "$run" "@sat" --set env.plan_saturate=true;;
  esac
done

# 3. Tables, figures, reference runs.
python scripts/results.py "$OUT" > docs/results-tables.md
for algo in masac-ca masac-ca+; do
  swarmctl plot $(ls -d "$OUT/$algo"-s? ) --kind curves --out "docs/figures/curves-$algo.png"
done
for algo in masac maddpg; do  # the baselines with the defaults (like for like), shipped as runs/reference/<algo>
  swarmctl plot $(ls -d "$OUT/$algo-defaults"-s? ) --kind curves --out "docs/figures/curves-$algo.png"
done
swarmctl plot "$OUT"/masac-ca-s? "$OUT"/masac-ca+-s? "$OUT"/masac-defaults-s? "$OUT"/maddpg-defaults-s? "$OUT/random" --kind sweep --label sweep --out docs/figures/sweep.png
best=$(python scripts/results.py "$OUT" --json | python -c 'import json,sys; print(json.load(sys.stdin)["masac-ca"]["best_seed"])')
swarmctl plot "$OUT/masac-ca-s$best" --kind trajectory --label table4 --cell w4-o1 --out docs/figures/trajectory-masac-ca.png
swarmctl plot "$OUT/masac-ca-s$best" --kind coordination --label table4 --cell w4-o1 --out docs/figures/coordination-masac-ca.png
plus=$(python scripts/results.py "$OUT" --json | python -c 'import json,sys; print(json.load(sys.stdin)["masac-ca+"]["best_seed"])')
swarmctl plot "$OUT/masac-ca+-s$plus" --kind trajectory --label table4 --cell w4-o1 --out docs/figures/trajectory-masac-ca+.png
plusplan=$(python scripts/results.py "$OUT" --json | python -c 'import json,sys; print(json.load(sys.stdin)["masac-ca+-plan"]["best_seed"])')
swarmctl plot "$OUT/masac-ca+-plan-s$plusplan" --kind trajectory --label table4 --cell w4-o1 --out docs/figures/trajectory-masac-ca+-plan.png
shield=$(python scripts/results.py "$OUT" --json | python -c 'import json,sys; print(json.load(sys.stdin)["masac-ca-shield"]["best_seed"])')
swarmctl plot "$OUT/masac-ca-shield-s$shield" --kind trajectory --label robust-shield --cell w3-o10 --out docs/figures/trajectory-masac-ca-shield.png
python scripts/ship_reference.py "$OUT"
# The planner references flown with the plan's sine saturated behind the UAV (env.plan_saturate,
# session 40; trained without it), shipped beside them as <name>-sat and evaluated afresh.
# And the masac-ca+ planner run that keeps formation most among those at >= 99 % in every Table 4
# row and >= 95 % in the robustness rows, all flown so, on 500 validation episodes a row
# (session 41: `swarmctl pick --by fkr`; it picked slot-clear seed 1 at 1600 episodes), shipped
# as masac-ca+-plan-fkr-sat.
rm -rf runs/reference/masac-ca+-plan-fkr-sat
swarmctl pick "$OUT"/masac-ca+-plan-s? "$OUT"/masac-ca+-plan-clear-s? "$OUT"/masac-ca+-plan-clear-1600-s? \
  "$OUT"/masac-ca+-plan-clear-saturate-s? --robust 1,3 \
  --episodes 500 --seed "$VAL_SEED" --by fkr --min-msr 0.99 --min-robust 0.95 --set env.plan_saturate=true \
  --label validation500-sat --copy runs/reference/masac-ca+-plan-fkr-sat --json > "$OUT/pick-fkr-sat.json"
for name in masac-ca-plan masac-ca+-plan masac-ca+-plan-fkr; do
  [ "$name" = masac-ca+-plan-fkr ] ||
    python scripts/ship_reference.py --copy "runs/reference/$name" "$name-sat" --flown-with env.plan_saturate=true
  ref="runs/reference/$name-sat"
  swarmctl eval --run "$ref" --wingmen 1..5 --obstacles 1 --episodes 100 --dt 0.1 --seed "$EVAL_SEED" --label table4 --json > /dev/null
  swarmctl eval --run "$ref" --wingmen 1,3 --obstacles 10 --perturb-goal --episodes 100 --dt 0.1 --seed "$EVAL_SEED" --label robust --json > /dev/null
  swarmctl eval --run "$ref" --wingmen 1,3 --obstacles 10 --perturb-goal --shield 2 --episodes 100 --dt 0.1 --seed "$EVAL_SEED" --label robust-shield --json > /dev/null
  swarmctl eval --run "$ref" --obstacles 1..10 --episodes 100 --dt 1 --seed "$EVAL_SEED" --label sweep --json > /dev/null
  swarmctl eval --run "$ref" --wingmen 1..5 --obstacles 1 --episodes 100 --dt 0.1 --seed "$VAL_SEED" --label validation --json > /dev/null
  swarmctl eval --run "$ref" --wingmen 1,3 --obstacles 10 --perturb-goal --episodes 100 --dt 0.1 --seed "$VAL_SEED" --label validation-robust --json > /dev/null
  python scripts/ship_reference.py --compact "$ref"  # the evaluations' space, left by HDF5, back (3.0 -> 1.4 MB)
done

# 4. How much formation keeping a wingman can reach behind the shipped leader (docs/results.md,
#    item 3 of the discussion; session 17): a planner that knows the leader's future path.
#    About 40 minutes on one core; FORMATION_BOUND=0 skips it.
if [ "${FORMATION_BOUND:-1}" != 0 ]; then
  lead=runs/reference/masac-ca
  python scripts/formation_bound.py $lead --wingmen 1..5 --seed "$EVAL_SEED" > "$OUT/formation-bound-slot.jsonl"
  python scripts/formation_bound.py $lead --wingmen 1..5 --seed "$EVAL_SEED" --target leader > "$OUT/formation-bound-leader.jsonl"
  python scripts/formation_bound.py $lead --wingmen 1..3 --seed "$EVAL_SEED" --start-speed 100,200 > "$OUT/formation-bound-slow.jsonl"
fi
