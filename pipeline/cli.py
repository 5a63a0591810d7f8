"""The ``reenact`` command: a thin layer over :mod:`pipeline.runner` and :mod:`pipeline.bench`."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from pipeline import __version__
from pipeline.registry import BY_NAME, STAGES
from stages.errors import InputError

app = typer.Typer(
    help="reenact: dashcam clip + GPS -> metric trajectory -> physics reenactment.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
STAGE_NAMES = ", ".join(s.name for s in STAGES)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"reenact {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    ctx: typer.Context,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars or stage messages.")] = False,
    version: Annotated[
        Optional[bool], typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = None,
) -> None:
    ctx.obj = {"quiet": quiet}


def _reporter(ctx: typer.Context):
    quiet = ctx.obj["quiet"]
    return (lambda line: None) if quiet else (lambda line: typer.echo(line, err=True))


def _fail(exc: InputError) -> None:
    typer.echo(f"reenact: error: {exc}", err=True)
    raise typer.Exit(code=2)


def _parse_sets(pairs: list[str]) -> dict[str, str]:
    overrides = {}
    for pair in pairs:
        field, sep, value = pair.partition("=")
        if not sep or not field:
            raise InputError(None, f"--set expects FIELD=VALUE, got '{pair}'")
        overrides[field.strip()] = value.strip()
    return overrides


@app.command()
def run(
    ctx: typer.Context,
    clip_or_scene: Annotated[Path, typer.Argument(help="A clip folder (with scene.yaml) or a scene file.")],
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="Run folder [default: outputs/<scene name>].")] = None,
    until: Annotated[Optional[str], typer.Option(help=f"Stop after this stage ({STAGE_NAMES}).")] = None,
    force: Annotated[bool, typer.Option("--force", help="Redo stages even if inputs and config are unchanged.")] = False,
) -> None:
    """Run the pipeline's stages in order on a clip, skipping those whose inputs are unchanged."""
    from pipeline.config import load_scene
    from pipeline.runner import run_pipeline

    try:
        if until is not None and until not in BY_NAME:
            raise InputError(None, f"--until: unknown stage '{until}' (stages: {STAGE_NAMES})")
        if out is None:
            _, scene, _ = load_scene(clip_or_scene)
            out = Path("outputs") / scene.name
        result = run_pipeline(clip_or_scene, out, until, force, ctx.obj["quiet"], _reporter(ctx))
    except InputError as exc:
        _fail(exc)
    _reporter(ctx)(f"run folder: {result.root}")


@app.command()
def stage(
    ctx: typer.Context,
    name: Annotated[str, typer.Argument(help=f"The stage ({STAGE_NAMES}).")],
    run_dir: Annotated[Path, typer.Argument(help="The run folder.")],
    set_: Annotated[
        list[str], typer.Option("--set", help="Override a config field of the stage: FIELD=VALUE (repeatable).")
    ] = [],  # noqa: B006 - typer reads the default, it is never mutated
    force: Annotated[bool, typer.Option("--force", help="Redo the stage even if nothing changed.")] = False,
) -> None:
    """Run one stage on a run folder whose earlier stages' artifacts exist."""
    from pipeline.runner import run_one_stage

    try:
        if name not in BY_NAME:
            raise InputError(None, f"unknown stage '{name}' (stages: {STAGE_NAMES})")
        run_one_stage(name, run_dir, _parse_sets(set_), force, ctx.obj["quiet"], _reporter(ctx))
    except InputError as exc:
        _fail(exc)


@app.command()
def bench(
    ctx: typer.Context,
    clips: Annotated[
        Optional[list[Path]], typer.Argument(help="Clip folders [default: every clip in sample_videos/].")
    ] = None,
    out: Annotated[Path, typer.Option("--out", "-o", help="Where bench.json goes.")] = Path("outputs/bench"),
) -> None:
    """Benchmark the stages on the sample clips: print a table, write bench.json."""
    from pipeline.bench import run_bench

    try:
        run_bench(clips or None, out, ctx.obj["quiet"], typer.echo)
    except InputError as exc:
        _fail(exc)


def entry() -> None:
    try:
        app()
    except KeyboardInterrupt:
        typer.echo("reenact: interrupted", err=True)
        sys.exit(130)


if __name__ == "__main__":
    entry()
