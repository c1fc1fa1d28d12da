#!/usr/bin/env bash
# `make demo`: the whole pipeline on a fresh synthetic NAVSIM-format world.
#   synth -> curate -> cache (navtrain, navtest) -> anchors -> fields -> baselines -> train -> predict
#   -> evaluate -> report
# Every stage is skipped when its manifest says it is already up to date, so a rerun is cheap.
# Size knobs (environment): DEMO_LOGS, DEMO_FRAMES, DEMO_EPOCHS.
set -euo pipefail
WS=${1:-data}
LOGS=${DEMO_LOGS:-28}
FRAMES=${DEMO_FRAMES:-60}
EPOCHS=${DEMO_EPOCHS:-}
FD=".venv/bin/flowdrive"
epochs_flag=()
[ -n "$EPOCHS" ] && epochs_flag=(--epochs "$EPOCHS")

step() { printf '\n== %s\n' "$*"; }

step "synthetic world: $LOGS logs x $FRAMES frames"
$FD synth -w "$WS" --logs "$LOGS" --frames-per-log "$FRAMES" --seed 0 --preview 2
step "curate navtrain / navtest (drop scenes constant velocity solves or the human fails)"
$FD curate -w "$WS"
for split in navtrain navtest; do
  step "cache $split"
  $FD cache -w "$WS" --split "$split"
done
step "anchors (K-Means, k=20)"
$FD anchors -w "$WS" --k 20
for split in navtrain navtest; do
  step "energy fields $split"
  $FD fields -w "$WS" --split "$split"
done
token=$(.venv/bin/python -c "import pyarrow.parquet as pq; print(pq.read_table('$WS/cache/navtest/scenes.parquet').column('token')[0])")
$FD fields -w "$WS" --split navtest --preview "$token"
$FD show -w "$WS" --split navtest --out "$WS/raw/previews/$token.png" "$token"
step "baselines: human and constant velocity"
$FD evaluate -w "$WS" --agent human --split navtest
$FD evaluate -w "$WS" --agent constant-velocity --split navtest
$FD evaluate -w "$WS" --agent pdm-closed --split navtest
for run in ego-mlp tiny; do
  step "train $run"
  $FD train -w "$WS" --config "manifests/experiments/$run.toml" --run "$run" "${epochs_flag[@]}"
  $FD predict -w "$WS" --run "$run" --split navtest --figures 2
  $FD evaluate -w "$WS" --run "$run" --split navtest
done
step "report"
$FD report -w "$WS" --table main
