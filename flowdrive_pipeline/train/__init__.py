"""Training: `flowdrive train` (`command.py`, `stage.run_train`).

run_train(experiment, Workspace.at("data"), run, resume=False)                 # stage.py
run_training(experiment, run_dir, train_set, val_set, anchors, resume=False)   # loop.py
"""
