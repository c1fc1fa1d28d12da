"""Training and prediction: `flowdrive train` / `flowdrive predict` (see `command.py`).

run_training(experiment, run_dir, train_set, val_set, anchors, resume=False)  # loop.py
run_prediction(run_dir, dataset, PredictConfig(...), device)                  # predict.py
"""
