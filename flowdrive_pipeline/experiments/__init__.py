"""Orchestration of whole experiments: `flowdrive run`, `flowdrive status`, `flowdrive sweep`.

An experiment (manifests/experiments/<plan>.toml) expands into steps, one per artifact (cache of a
split, anchors, fields of a parameter set, a trained run, its predictions and evaluation), wired
by the stage DAG that stages/*.toml declare. Each finished step leaves a record beside its
artifact; a step whose record matches its current parameters and inputs is skipped.
"""
