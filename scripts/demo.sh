#!/usr/bin/env bash
# `make demo`: the whole pipeline on a fresh synthetic NAVSIM-format world, ending in the report.
#   `flowdrive run manifests/experiments/demo.toml`: synth -> curate -> navhard follow-ups -> cache
#   (navtrain, navtest, navhard) -> anchors -> fields (σ 10) -> baselines (human, PDM-Closed,
#   constant velocity) -> train ego MLP (30 epochs), FlowDrive, its all-off variant and GT
#   perception (16 epochs) -> predict (also with sensors zeroed / shuffled) -> evaluate (one-stage
#   navtest, two-stage navhard) -> report (95 % CIs, sensor ablation, figures)
# Every step is skipped when its record says it is current, so a rerun is cheap and a killed demo
# resumes; `make paper` afterwards in the same workspace reuses the world and the shared runs.
# Size knobs (environment): DEMO_LOGS, DEMO_FRAMES, DEMO_TEST_FRACTION (the plan's [world]),
# DEMO_EPOCHS, DEMO_WORKERS.
set -euo pipefail
WS=${1:-data}
WORKERS=${DEMO_WORKERS:-2}
FD=${FLOWDRIVE:-.venv/bin/flowdrive}
PLAN=manifests/experiments/demo.toml
flags=()
[ -n "${DEMO_LOGS:-}" ] && flags+=(--world "logs=$DEMO_LOGS")
[ -n "${DEMO_FRAMES:-}" ] && flags+=(--world "frames_per_log=$DEMO_FRAMES")
[ -n "${DEMO_TEST_FRACTION:-}" ] && flags+=(--world "test_fraction=$DEMO_TEST_FRACTION")
epochs=()
[ -n "${DEMO_EPOCHS:-}" ] && epochs=(--epochs "$DEMO_EPOCHS")
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}  # one thread per worker: 2 workers on 2 cores

step() { printf '\n== %s\n' "$*"; }

step "experiment plan $PLAN (status, then run)"
$FD status -w "$WS" "$PLAN" "${flags[@]}" | tail -1
$FD run -w "$WS" "$PLAN" --workers "$WORKERS" "${flags[@]}" "${epochs[@]}"
step "previews"
token=$(.venv/bin/python -c "import pyarrow.parquet as pq; print(pq.read_table('$WS/cache/navtest/scenes.parquet').column('token')[0])")
$FD fields -w "$WS" --split navtest --preview "$token"
$FD show -w "$WS" --split navtest --out "$WS/raw/previews/$token.png" "$token"
echo "report: $WS/reports/demo/"
