"""`flowdrive`: one thin command per stage; all logic lives in the stage modules.

flowdrive synth --logs 8 --seed 0
flowdrive cache --split navtrain
flowdrive anchors --k 20
flowdrive fields --sigma 10
flowdrive train --config manifests/experiments/tiny.toml
flowdrive predict --run tiny --split navtest
flowdrive evaluate --agent human --split navtest
"""

from __future__ import annotations

import importlib
import sys

import typer

from flowdrive_pipeline.errors import FlowdriveError

app = typer.Typer(
    name="flowdrive",
    help="FlowDrive pipeline: NAVSIM data, cache, anchors, fields, train, predict, EPDMS.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# (command name, module, function): each stage module owns its command's flags.
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("synth", "flowdrive_pipeline.synth.command", "synth"),
    ("show", "flowdrive_pipeline.synth.command", "show"),
    ("synth-followups", "flowdrive_pipeline.synth.followups_command", "synth_followups"),
    ("cache", "flowdrive_pipeline.cache.command", "cache"),
    ("anchors", "flowdrive_pipeline.anchors.command", "anchors"),
    ("fields", "flowdrive_pipeline.fields.command", "fields"),
    ("train", "flowdrive_pipeline.train.command", "train"),
    ("predict", "flowdrive_pipeline.predict.command", "predict"),
    ("evaluate", "flowdrive_pipeline.metrics.command", "evaluate"),
    ("score-vocab", "flowdrive_pipeline.metrics.command", "score_vocab"),
    ("report", "flowdrive_pipeline.report.command", "report"),
    ("sweep", "flowdrive_pipeline.report.command", "sweep"),
)
# The sweep's grid flags take several values each (`--sigma 10 20 40`), as does train's
# `--seeds 0 1 2`; the commands parse their extra arguments themselves.
EXTRA_ARGS_COMMANDS = {"sweep", "train"}


def _register() -> None:
    for name, module_name, function in COMMANDS:
        module = importlib.import_module(module_name)
        settings = (
            {"allow_extra_args": True, "ignore_unknown_options": True}
            if name in EXTRA_ARGS_COMMANDS
            else None
        )
        app.command(name, context_settings=settings)(getattr(module, function))


def main() -> None:
    _register()
    try:
        app()
    except FlowdriveError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)


if __name__ == "__main__":
    main()
