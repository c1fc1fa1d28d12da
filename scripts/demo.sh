#!/usr/bin/env bash
# `make demo`: the whole pipeline on a fresh synthetic NAVSIM-format world, ending in the report.
#   synth -> curate -> `flowdrive run manifests/experiments/demo.toml`: navhard follow-ups -> cache
#   (navtrain, navtest, navhard) -> anchors -> fields (σ 10) -> baselines (human, PDM-Closed,
#   constant velocity) -> train ego MLP (30 epochs), FlowDrive, its all-off variant and GT
#   perception (16 epochs) -> predict (also with sensors zeroed / shuffled) -> evaluate (one-stage navtest,
#   two-stage navhard) -> report (95 % CIs, sensor ablation, figures)
# Every step is skipped when its record says it is current, so a rerun is cheap and a killed demo
# resumes. Size knobs (environment): DEMO_LOGS, DEMO_FRAMES, DEMO_TEST_FRACTION, DEMO_EPOCHS,
# DEMO_WORKERS.
set -euo pipefail
WS=${1:-data}
LOGS=${DEMO_LOGS:-90}
FRAMES=${DEMO_FRAMES:-60}
TEST_FRACTION=${DEMO_TEST_FRACTION:-0.245}  # 22 navtest logs, 68 navtrain logs
EPOCHS=${DEMO_EPOCHS:-}
WORKERS=${DEMO_WORKERS:-2}
FD=${FLOWDRIVE:-.venv/bin/flowdrive}
epochs_flag=()
[ -n "$EPOCHS" ] && epochs_flag=(--epochs "$EPOCHS")
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}  # one thread per worker: 2 workers on 2 cores

step() { printf '\n== %s\n' "$*"; }

step "synthetic world: $LOGS logs x $FRAMES frames"
$FD synth -w "$WS" --logs "$LOGS" --frames-per-log "$FRAMES" --test-fraction "$TEST_FRACTION" \
    --seed 0 --preview 2 --workers "$WORKERS"
step "curate navtrain / navtest (drop scenes constant velocity solves or the human fails)"
$FD curate -w "$WS" --workers "$WORKERS"
step "experiment plan manifests/experiments/demo.toml (status, then run)"
$FD status -w "$WS" manifests/experiments/demo.toml | tail -1
$FD run -w "$WS" manifests/experiments/demo.toml --workers "$WORKERS" "${epochs_flag[@]}"
step "previews"
token=$(.venv/bin/python -c "import pyarrow.parquet as pq; print(pq.read_table('$WS/cache/navtest/scenes.parquet').column('token')[0])")
$FD fields -w "$WS" --split navtest --preview "$token"
$FD show -w "$WS" --split navtest --out "$WS/raw/previews/$token.png" "$token"
echo "report: $WS/reports/demo/"
