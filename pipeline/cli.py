"""The ``reenact`` command: a thin layer over :mod:`pipeline.runner` and :mod:`pipeline.bench`.

Every way a command can end is decided in :func:`main`: a bad input or an unusable output folder is
one line ``reenact: error: <file>: <problem>`` and exit 2; Ctrl-C and SIGTERM are
``reenact: interrupted`` and exit 130 / 143 (once the work is done, in the interpreter's teardown,
they change nothing: :func:`entry`); a bug is one line pointing at a log holding the traceback, and
exit 1. No traceback reaches the terminal.
"""
from __future__ import annotations

import logging
import os
import signal
import sys
import tempfile
import traceback
from pathlib import Path
from typing import Annotated, Optional

import typer
from typer._click.exceptions import ClickException, NoArgsIsHelpError

from pipeline import __version__
from pipeline.registry import BY_NAME, STAGES
from stages.errors import InputError, Interrupted, interruption
from stages.simulate.library import PRUNE_TOLERANCE_M

app = typer.Typer(
    help="reenact: dashcam clip + GPS -> metric trajectory -> physics reenactment.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)
STAGE_NAMES = ", ".join(s.name for s in STAGES)
EXIT_INPUT_ERROR = 2
EXIT_BUG = 1


def _version(value: bool) -> None:
    if value:
        typer.echo(f"reenact {__version__}")
        raise typer.Exit()


@app.callback()
def callback(
    ctx: typer.Context,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars, stage messages or warnings.")] = False,
    version: Annotated[
        Optional[bool], typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = None,
) -> None:
    ctx.obj = {"quiet": quiet}
    _log_to_terminal(logging.ERROR if quiet else logging.WARNING)


def _log_to_terminal(level: int) -> None:
    """The stages' warnings, one line each on stderr (the same lines are in their stats.json)."""
    logger = logging.getLogger("reenact")
    logger.handlers.clear()
    handler = logging.StreamHandler()  # sys.stderr as it is now, so a test's capture sees it
    handler.setFormatter(logging.Formatter("reenact: %(message)s"))
    logger.addHandler(handler)
    logger.setLevel(level)
    logger.propagate = False


def _reporter(ctx: typer.Context):
    quiet = ctx.obj["quiet"]
    return (lambda line: None) if quiet else (lambda line: typer.echo(line, err=True))


def _parse_sets(pairs: list[str]) -> dict[str, str]:
    overrides = {}
    for pair in pairs:
        field, sep, value = pair.partition("=")
        if not sep or not field.strip():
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

    if until is not None and until not in BY_NAME:
        raise InputError(None, f"--until: unknown stage '{until}' (stages: {STAGE_NAMES})")
    if out is None:
        _, scene, _ = load_scene(clip_or_scene)
        out = Path("outputs") / scene.name
    result = run_pipeline(clip_or_scene, out, until, force, ctx.obj["quiet"], _reporter(ctx))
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

    if name not in BY_NAME:
        raise InputError(None, f"unknown stage '{name}' (stages: {STAGE_NAMES})")
    run_one_stage(name, run_dir, _parse_sets(set_), force, ctx.obj["quiet"], _reporter(ctx))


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

    run_bench(clips or None, out, ctx.obj["quiet"], typer.echo)


@app.command()
def view(
    run_dir: Annotated[Path, typer.Argument(help="The run folder.")],
    web: Annotated[bool, typer.Option("--web", help="Serve the web viewer locally instead of the native one.")] = False,
) -> None:
    """Open a run's compare/recording.rrd in the Rerun viewer."""
    from pipeline.viewer import open_recording

    open_recording(run_dir, web)


library_app = typer.Typer(
    help="The path library (paper eq. 3): optimised segments kept across runs.", no_args_is_help=True
)
app.add_typer(library_app, name="library")
LibraryPathOption = Annotated[
    Optional[Path],
    typer.Option("--path", help="The library file [default: $REENACT_LIBRARY, else in the user's cache folder]."),
]


def _library(path: Optional[Path]):
    """The library at ``path`` (which must exist), or at the default path (None if none yet)."""
    from stages.simulate.library import PathLibrary, default_library_path

    if path is not None and not path.exists():
        raise InputError(path, "no such path library")
    path = default_library_path() if path is None else path
    return (PathLibrary(path) if path.exists() else None), path


@library_app.command("stats")
def library_stats(path: LibraryPathOption = None) -> None:
    """Print the library's entries, keys, hits, revision and size."""
    library, path = _library(path)
    if library is None:
        typer.echo(f"library: {path} (none yet)\nentries: 0")
        return
    stats = library.stats()
    typer.echo(f"library: {path}")
    typer.echo(f"entries: {stats['entries']}")
    typer.echo(f"vehicle keys: {stats['vehicle_keys']}")
    typer.echo(f"hits: {stats['hits_total']} (on {stats['entries_hit']} entries)")
    typer.echo(f"revision: {stats['revision']}")
    typer.echo(f"file size: {stats['file_size_bytes']} bytes")


@library_app.command("prune")
def library_prune(
    path: LibraryPathOption = None,
    tolerance_m: Annotated[
        float, typer.Option("--tolerance-m", min=0.0, help="Shapes closer than this (RMS, m) are duplicates.")
    ] = PRUNE_TOLERANCE_M,
) -> None:
    """Remove near-duplicates: one vehicle key, equation 3 passed at a strict δ, shapes within the tolerance."""
    library, _ = _library(path)
    removed = 0 if library is None else library.prune(shape_tolerance_m=tolerance_m)
    typer.echo(f"removed {removed} near-duplicate entries")


@library_app.command("clear")
def library_clear(path: LibraryPathOption = None) -> None:
    """Remove every entry of the library."""
    library, _ = _library(path)
    removed = 0 if library is None else library.clear()
    typer.echo(f"removed {removed} entries")


def _error(line: str, code: int) -> int:
    typer.echo(f"reenact: {line}", err=True)
    return code


def _os_problem(exc: OSError) -> str:
    what = exc.strerror or str(exc)
    return f"{exc.filename}: {what}" if exc.filename is not None else what


def _bug_report(exc: BaseException) -> str:
    """Write the traceback of an unexpected error to a log file; say where (or why not)."""
    try:
        fd, path = tempfile.mkstemp(prefix="reenact-error-", suffix=".log")
        with os.fdopen(fd, "w") as log:
            log.write(f"reenact {__version__}, argv {sys.argv!r}\n")
            log.write("".join(traceback.format_exception(exc)))
    except OSError as log_error:
        return f"not written: {log_error.strerror}; set REENACT_TRACEBACK=1 to see it"
    return f"traceback in {path}"


def _raise_interrupted(signum, frame) -> None:
    raise Interrupted(signum)


def main(argv: list[str] | None = None) -> int:
    """Run one command; every outcome becomes an exit code and at most one line on stderr."""
    # Both signals unwind as Interrupted, which typer does not swallow as it does KeyboardInterrupt.
    previous = {s: signal.signal(s, _raise_interrupted) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        result = app(args=argv, prog_name="reenact", standalone_mode=False)
        return result if isinstance(result, int) else 0
    except InputError as exc:
        return _error(f"error: {exc}", EXIT_INPUT_ERROR)
    except NoArgsIsHelpError as exc:
        typer.echo(exc.format_message(), err=True)
        return EXIT_INPUT_ERROR
    except ClickException as exc:  # usage: a missing argument, an unknown option
        return _error(f"error: {exc.format_message()} (see 'reenact --help')", EXIT_INPUT_ERROR)
    except Interrupted as exc:
        return _error("interrupted", 128 + exc.signum)
    except OSError as exc:  # the output folder: unwritable, full disk, a file in the way
        return _error(f"error: {_os_problem(exc)}", EXIT_INPUT_ERROR)
    except Exception as exc:  # noqa: BLE001 - a bug: one line here, the traceback in a log
        if interrupted := interruption(exc):
            return _error("interrupted", 128 + interrupted.signum)
        if os.environ.get("REENACT_TRACEBACK"):
            raise
        return _error(f"internal error: {type(exc).__name__}: {exc} (a bug; {_bug_report(exc)})", EXIT_BUG)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def entry() -> None:
    code = main()
    # The work is over and its outputs complete: a signal in the interpreter's teardown (0.4 s of
    # C-level finalisation after a simulate) would kill the process without a word; it exits with
    # the work's own code instead.
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_IGN)
    sys.exit(code)


if __name__ == "__main__":
    entry()
