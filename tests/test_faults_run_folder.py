"""Faults around the run folder: failed, interrupted and killed re-runs, concurrency, a damaged
manifest, an unusable output folder, and a cache that sees every change of code and input.

In every case a good output is never lost and a stale one is never served."""
from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from filelock import FileLock

from conftest import assert_clean_failure, build_clip
from pipeline.codehash import PROJECT_ROOT
from stages.artifacts import Run

GPS_ONLY_DRIVE_S = np.arange(0.0, 20.0)
LONG_DRIVE_S = np.arange(0.0, 120.0)
"""Long enough that the simulate stage takes seconds, so a signal lands while it writes."""


def statuses(out: Path) -> dict[str, str]:
    return {name: record["status"] for name, record in json.loads((out / "run.json").read_text())["stages"].items()}


def folder_bytes(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def no_staging_left(out: Path) -> bool:
    return not list(out.glob(".*.partial")) and not list(out.glob(".*.old"))


@pytest.fixture
def finished_run(make_clip, cli, tmp_path):
    """A GPS-only clip run up to the simulation (compare, whose plots cost most, is not needed
    here): (clip, run folder)."""
    clip = make_clip(video=False, gps_t_s=GPS_ONLY_DRIVE_S)
    out = tmp_path / "run"
    assert cli("--quiet", "run", clip, "--out", out, "--until", "simulate").code == 0
    return clip, out


def break_gps(clip: Path) -> None:
    (clip / "gps.nmea").write_text("$GPGSV,1,1,00*79\n")


# -- a failed re-run ----------------------------------------------------------------------------
def test_a_failed_rerun_keeps_the_previous_output(finished_run, cli):
    clip, out = finished_run
    before = folder_bytes(out / "ingest")
    gps = (clip / "gps.nmea").read_text()
    break_gps(clip)
    assert_clean_failure(cli("--quiet", "run", clip, "--out", out), "gps.nmea", "no valid GPS fix")
    assert folder_bytes(out / "ingest") == before
    (clip / "gps.nmea").write_text(gps)


def test_a_failed_rerun_is_recorded_with_its_error_and_later_stages_are_stale(finished_run, cli):
    clip, out = finished_run
    break_gps(clip)
    cli("--quiet", "run", clip, "--out", out)
    manifest = json.loads((out / "run.json").read_text())
    assert manifest["stages"]["ingest"]["status"] == "failed"
    assert "no valid GPS fix" in manifest["stages"]["ingest"]["error"]
    assert statuses(out)["fuse"] == statuses(out)["simulate"] == "stale"


def test_a_stage_refuses_to_run_on_a_failed_upstream(finished_run, cli):
    clip, out = finished_run
    break_gps(clip)
    cli("--quiet", "run", clip, "--out", out)
    assert_clean_failure(cli("--quiet", "stage", "fuse", out), "run.json", "stage 'ingest' failed", "re-run it before 'fuse'")


def test_a_stage_refuses_to_run_on_a_stale_upstream(finished_run, cli):
    clip, out = finished_run
    assert cli("--quiet", "stage", "ingest", out, "--set", "gps_margin_s=0").code == 0
    assert_clean_failure(cli("--quiet", "stage", "simulate", out), "stage 'fuse' is stale", "made from an earlier output of ingest")


def test_restoring_the_input_serves_the_kept_outputs_without_recomputing(finished_run, cli):
    clip, out = finished_run
    gps = (clip / "gps.nmea").read_text()
    simulated = folder_bytes(out / "simulate")
    break_gps(clip)
    cli("--quiet", "run", clip, "--out", out)
    (clip / "gps.nmea").write_text(gps)
    result = cli("run", clip, "--out", out)
    assert result.code == 0
    assert all(f"{name}: unchanged, skipped" in result.err for name in ("ingest", "fuse", "simulate"))
    assert set(statuses(out).values()) == {"done", "not_applicable"}
    assert folder_bytes(out / "simulate") == simulated


def test_a_failed_override_is_not_recorded_as_the_runs_config(make_clip, cli, tmp_path):
    clip, out = make_clip(), tmp_path / "run"
    assert cli("--quiet", "run", clip, "--out", out, "--until", "track").code == 0
    before = folder_bytes(out / "track")
    result = cli("--quiet", "stage", "track", out, "--set", "min_features=100000")
    assert result.code == 2 and "video.mp4" in result.lines[0]
    assert folder_bytes(out / "track") == before
    manifest = json.loads((out / "run.json").read_text())
    assert manifest["config"]["track"]["min_features"] == 50
    assert manifest["stages"]["track"]["attempted_config"]["min_features"] == 100000


def test_a_successful_override_is_recorded_and_makes_later_stages_stale(finished_run, cli):
    clip, out = finished_run
    assert cli("--quiet", "stage", "ingest", out, "--set", "gps_margin_s=0").code == 0
    assert json.loads((out / "run.json").read_text())["config"]["ingest"]["gps_margin_s"] == 0.0
    assert statuses(out)["ingest"] == "done"
    assert statuses(out)["fuse"] == "stale"


def test_a_forced_rerun_of_unchanged_inputs_leaves_later_stages_done(finished_run, cli):
    clip, out = finished_run
    assert cli("--quiet", "stage", "ingest", out, "--force").code == 0
    assert statuses(out)["fuse"] == statuses(out)["simulate"] == "done"
    assert cli("--quiet", "stage", "simulate", out).code == 0


def test_a_stage_without_its_upstream_output_refuses(make_clip, cli, tmp_path):
    clip, out = make_clip(), tmp_path / "run"
    assert cli("--quiet", "run", clip, "--out", out, "--until", "ingest").code == 0
    assert_clean_failure(cli("--quiet", "stage", "fuse", out), "stage 'track' has no complete output", "run it before 'fuse'")


def test_a_bug_in_a_stage_is_one_line_with_a_log_and_keeps_the_previous_output(finished_run, cli, monkeypatch):
    clip, out = finished_run
    before = folder_bytes(out / "fuse")

    def broken(run, cfg):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr("stages.fuse.stage.run", broken)
    line = assert_clean_failure(cli("--quiet", "stage", "fuse", out, "--force"), "internal error", "ZeroDivisionError", code=1)
    log = Path(line.rsplit("traceback in ", 1)[1].rstrip(")"))
    assert "Traceback" in log.read_text()
    assert folder_bytes(out / "fuse") == before
    assert no_staging_left(out)


# -- an artifact changed by hand ------------------------------------------------------------------
def test_an_output_edited_by_hand_is_made_again_not_served(finished_run, cli):
    clip, out = finished_run
    table = out / "ingest" / "gps.csv"
    made = table.read_text()
    table.write_text(made.replace("5.", "6.", 3))
    result = cli("run", clip, "--out", out)
    assert result.code == 0
    assert "ingest: done" in result.err
    assert table.read_text() == made
    assert "fuse: unchanged, skipped" in result.err  # made from an ingest output equal to the new one


def test_adamaged_artifact_read_by_a_stage_is_named(finished_run, cli):
    clip, out = finished_run
    (out / "ingest" / "origin.json").write_text("{not json")
    from stages.errors import InputError

    with pytest.raises(InputError, match="origin.json: damaged"):
        Run(out).read_json("ingest", "origin.json")


def test_a_stage_refuses_an_upstream_output_changed_by_hand(finished_run, cli):
    clip, out = finished_run
    (out / "ingest" / "origin.json").write_text("{not json")
    assert_clean_failure(cli("--quiet", "stage", "fuse", out), "stage 'ingest' has no complete output", "changed")


# -- run.json and scene.json damaged --------------------------------------------------------------
def test_a_truncated_manifest_is_moved_aside_and_the_run_goes_on(finished_run, cli):
    clip, out = finished_run
    manifest = out / "run.json"
    manifest.write_text(manifest.read_text()[:100])
    result = cli("run", clip, "--out", out)
    assert result.code == 0, result.lines
    assert "damaged, moved to run.json.damaged-" in result.err
    assert "simulate: unchanged, skipped" in result.err  # the outputs describe themselves
    assert json.loads(manifest.read_text())["stages"]["simulate"]["status"] == "done"


@pytest.mark.parametrize("text", ['{"stages": {"ingest": null}}', '{"stages": [], "config": 3}', "[1, 2]"])
def test_a_manifest_of_the_wrong_shape_is_taken_as_damaged(finished_run, cli, text):
    clip, out = finished_run
    (out / "run.json").write_text(text)
    result = cli("stage", "simulate", out)
    assert result.code == 0, result.lines
    assert "damaged, moved to" in result.err and "simulate: unchanged, skipped" in result.err


def test_a_provenance_of_the_wrong_shape_means_no_complete_output(finished_run, cli):
    clip, out = finished_run
    (out / "simulate" / "provenance.json").write_text('{"status": "done"}')
    assert "simulate: done" in cli("run", clip, "--out", out).err


def test_a_scene_setting_that_replaces_a_set_override_is_said(finished_run, cli):
    clip, out = finished_run
    assert cli("--quiet", "stage", "ingest", out, "--set", "gps_margin_s=0").code == 0
    result = cli("run", clip, "--out", out)
    assert "ingest: scene.yaml sets gps_margin_s unlike run.json; the scene file's settings apply" in result.err


def test_a_truncated_manifest_does_not_block_a_single_stage(finished_run, cli):
    clip, out = finished_run
    (out / "run.json").write_text('{"stages": {"ingest": ')
    assert cli("--quiet", "stage", "ingest", out).code == 0


def test_a_damaged_scene_record_is_named(finished_run, cli):
    clip, out = finished_run
    (out / "scene.json").write_text("[1, 2")
    assert_clean_failure(cli("--quiet", "stage", "fuse", out), "scene.json", "damaged", "reenact run")


# -- the output folder ----------------------------------------------------------------------------
def test_an_output_folder_that_is_a_file(make_clip, cli, tmp_path):
    out = tmp_path / "taken"
    out.write_text("a file")
    assert_clean_failure(cli("--quiet", "run", make_clip(), "--out", out), "taken", "is a file")
    assert out.read_text() == "a file"


def test_an_output_folder_below_a_file(make_clip, cli, tmp_path):
    (tmp_path / "file").write_text("")
    assert_clean_failure(cli("--quiet", "run", make_clip(), "--out", tmp_path / "file" / "run"), "cannot create the run folder")


def test_an_output_folder_name_too_long(make_clip, cli, tmp_path):
    assert_clean_failure(cli("--quiet", "run", make_clip(), "--out", tmp_path / ("x" * 300)), "cannot create the run folder")


def test_a_stage_on_a_folder_that_is_no_run(cli, tmp_path):
    assert_clean_failure(cli("--quiet", "stage", "ingest", tmp_path / "empty"), "scene.json", "reenact run")
    assert not (tmp_path / "empty").exists()


def test_an_input_that_vanished_since_the_run_began_is_named(finished_run, cli):
    clip, out = finished_run
    (clip / "gps.nmea").unlink()
    assert_clean_failure(cli("--quiet", "stage", "ingest", out), "gps.nmea", "no longer exists")


def test_an_input_edited_since_the_run_began_reruns_a_single_stage(finished_run, cli):
    clip, out = finished_run
    with (clip / "gps.nmea").open("a") as f:
        f.write("$GPGSV,1,1,00*79\n")
    assert "ingest: done" in cli("stage", "ingest", out).err


def test_a_full_disk_keeps_the_previous_output(finished_run, tmp_path):
    """A file-size limit stands in for a full disk: writing trajectories.csv fails mid-stage."""
    clip, out = finished_run
    before = folder_bytes(out / "simulate")

    def small_files():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit then fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (64_000, 64_000))

    result = subprocess.run(
        [sys.executable, "-m", "pipeline.cli", "--quiet", "stage", "simulate", str(out), "--force"],
        capture_output=True, text=True, preexec_fn=small_files, timeout=120,
    )  # fmt: skip
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1, lines
    assert "File too large" in lines[0] and "previous output is kept" in lines[0]
    assert folder_bytes(out / "simulate") == before
    assert no_staging_left(out)


# -- kills and signals ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def long_run(tmp_path_factory):
    """A run whose simulate stage takes seconds: (run folder, its simulate output's bytes). The
    tests that share it each leave its outputs as they found them."""
    from pipeline.runner import run_pipeline

    root = tmp_path_factory.mktemp("long")
    clip = build_clip(root / "clip", video=False, gps_t_s=LONG_DRIVE_S)
    out = run_pipeline(clip, root / "run", None, False, True, lambda line: None).root
    return out, folder_bytes(out / "simulate")


def start_and_hit(out: Path, signum: int) -> subprocess.CompletedProcess:
    """Re-run simulate in a process of its own; send ``signum`` once it is writing its output."""
    process = subprocess.Popen(
        [sys.executable, "-m", "pipeline.cli", "--quiet", "stage", "simulate", str(out), "--force"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while not (out / ".simulate.partial").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert (out / ".simulate.partial").exists(), "the stage never started"
    time.sleep(0.3)
    process.send_signal(signum)
    stdout, stderr = process.communicate(timeout=60)
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["ctrl-c", "sigterm"])
def test_a_signal_ends_with_one_line_and_keeps_the_previous_output(long_run, signum, code):
    out, before = long_run
    result = start_and_hit(out, signum)
    assert result.returncode == code
    assert result.stderr.strip() == "reenact: interrupted"
    assert folder_bytes(out / "simulate") == before
    assert no_staging_left(out)
    assert "interrupted" in json.loads((out / "run.json").read_text())["stages"]["simulate"]["error"]


def test_a_signal_that_a_c_extension_wraps_in_a_systemerror_still_ends_as_interrupted(long_run, monkeypatch, capsys):
    """A signal handled inside a Python call that a C extension makes and does not check (numba's
    boxing of a compiled function's arrays calls its unpickler) comes out of the extension as a
    SystemError caused by the interruption; CI met it once. It is still an interruption."""
    from pipeline.cli import main
    from stages.errors import Interrupted
    from stages.simulate import servo

    def compiled_call_hit_by_sigterm(*args):
        cause = Interrupted(signal.SIGTERM)
        raise SystemError("CPUDispatcher(servo_commands) returned a result with an exception set") from cause

    out, before = long_run
    monkeypatch.setattr(servo, "servo_commands", compiled_call_hit_by_sigterm)
    assert main(["--quiet", "stage", "simulate", str(out), "--force"]) == 128 + signal.SIGTERM
    assert capsys.readouterr().err.strip() == "reenact: interrupted"
    assert folder_bytes(out / "simulate") == before
    assert no_staging_left(out)
    assert "interrupted" in json.loads((out / "run.json").read_text())["stages"]["simulate"]["error"]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_a_signal_after_the_work_is_done_leaves_its_exit_code(signum):
    """A signal in the interpreter's teardown (an exit handler sends it here) neither kills the
    process nor changes what the command's own outcome was."""
    teardown_hit = (
        "import atexit, os, sys, time\n"
        f"atexit.register(lambda: (os.kill(os.getpid(), {int(signum)}), time.sleep(0.2)))\n"
        "sys.argv = ['reenact', '--version']\n"
        "from pipeline.cli import entry\n"
        "entry()\n"
    )
    result = subprocess.run([sys.executable, "-c", teardown_hit], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("reenact 0.") and result.stderr == ""


def test_kill_9_keeps_the_previous_output_and_the_next_command_cleans_up(long_run, cli):
    out, before = long_run
    assert start_and_hit(out, signal.SIGKILL).returncode == -signal.SIGKILL
    assert folder_bytes(out / "simulate") == before
    result = cli("stage", "simulate", out)  # the killed attempt was forced: the kept output still fits
    assert result.code == 0 and "simulate: unchanged, skipped" in result.err
    assert no_staging_left(out)
    assert statuses(out)["simulate"] == "done"


def test_kill_between_the_two_renames_is_undone(tmp_path):
    """The one moment two renames leave no stage folder: the previous one is put back."""
    run = Run(tmp_path)
    (tmp_path / ".fuse.old").mkdir()
    (tmp_path / ".fuse.old" / "trajectory.csv").write_text("previous")
    (tmp_path / ".track.partial").mkdir()
    run.recover()
    assert (tmp_path / "fuse" / "trajectory.csv").read_text() == "previous"
    assert no_staging_left(tmp_path)


def test_kill_after_the_new_output_moved_in_keeps_the_new_one(tmp_path):
    run = Run(tmp_path)
    for folder, text in (("fuse", "new"), (".fuse.old", "previous")):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "trajectory.csv").write_text(text)
    run.recover()
    assert (tmp_path / "fuse" / "trajectory.csv").read_text() == "new"
    assert no_staging_left(tmp_path)


WORKER_SCRIPT = """
import sys, time
from stages.workers import worker_pool
with worker_pool(2) as pool:
    jobs = [pool.apply_async(time.sleep, (60,)) for _ in range(2)]
    import multiprocessing
    print(" ".join(str(p.pid) for p in multiprocessing.active_children()), flush=True)
    time.sleep(60)
"""


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:  # a zombie has ended; it only waits to be reaped
        return f.read().split()[2] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_worker_processes_end_with_a_killed_parent():
    parent = subprocess.Popen([sys.executable, "-c", WORKER_SCRIPT], stdout=subprocess.PIPE, text=True, cwd=PROJECT_ROOT)
    workers = [int(pid) for pid in parent.stdout.readline().split()]
    assert len(workers) >= 2
    parent.kill()
    parent.wait()
    deadline = time.monotonic() + 10
    while any(alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(pid) for pid in workers)


def test_worker_processes_are_ended_when_the_block_fails():
    import multiprocessing

    from stages.workers import worker_pool

    start = time.monotonic()
    with pytest.raises(RuntimeError), worker_pool(1) as pool:
        pool.apply_async(time.sleep, (60,))
        raise RuntimeError("the stage failed")
    assert time.monotonic() - start < 20
    assert not multiprocessing.active_children()


# -- concurrency ----------------------------------------------------------------------------------
def test_a_second_reenact_on_a_busy_run_folder_refuses(finished_run, cli):
    clip, out = finished_run
    with FileLock(out / ".lock"):
        assert_clean_failure(cli("--quiet", "run", clip, "--out", out), str(out), "in use by another reenact")
        assert_clean_failure(cli("--quiet", "stage", "fuse", out), "in use by another reenact")


@pytest.mark.slow  # 8-12 s: the fast lane's budget is 2 min
def test_two_runs_at_once_on_one_folder_leave_one_complete_result(make_clip, tmp_path):
    clip = make_clip(video=False, gps_t_s=LONG_DRIVE_S)
    out = tmp_path / "shared"
    command = [sys.executable, "-m", "pipeline.cli", "--quiet", "run", str(clip), "--out", str(out)]
    first = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not (out / ".lock.owner").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert (out / ".lock.owner").exists(), "the first run never took the lock"
    second = subprocess.run(command, capture_output=True, text=True, timeout=120)
    first_err = first.communicate(timeout=120)[1]
    assert first.returncode == 0, first_err
    assert second.returncode == 2 and "in use by another reenact" in second.stderr
    assert len(second.stderr.strip().splitlines()) == 1
    assert set(statuses(out).values()) == {"done", "not_applicable"}
    assert (out / "simulate" / "trajectories.csv").is_file()


def test_the_lock_is_released_after_a_failure(make_clip, cli, tmp_path):
    clip, out = make_clip(), tmp_path / "run"
    break_gps(clip)
    assert cli("--quiet", "run", clip, "--out", out, "--until", "ingest").code == 2
    with FileLock(out / ".lock", timeout=0):
        pass


# -- the cache sees code changes ------------------------------------------------------------------
@pytest.fixture
def project_copy(tmp_path):
    """The project's packages in a folder of their own, for a test that edits their source."""
    copy = tmp_path / "project"
    for package in ("pipeline", "stages"):
        shutil.copytree(PROJECT_ROOT / package, copy / package, ignore=shutil.ignore_patterns("__pycache__"))
    return copy


def run_in(copy: Path, *args) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(copy), "PYTHONDONTWRITEBYTECODE": "1"}
    return subprocess.run(
        [sys.executable, "-m", "pipeline.cli", *map(str, args)], capture_output=True, text=True, cwd=copy, env=env,
        timeout=120,
    )  # fmt: skip


@pytest.mark.slow  # 8-12 s: the fast lane's budget is 2 min
def test_an_edit_to_a_shared_module_reruns_the_stages_that_import_it(project_copy, make_clip, tmp_path):
    clip, out = make_clip(), tmp_path / "run"
    args = ("run", clip, "--out", out, "--until", "ingest")
    assert run_in(project_copy, *args).returncode == 0
    assert "ingest: unchanged, skipped" in run_in(project_copy, *args).stderr
    with (project_copy / "stages" / "gps.py").open("a") as f:
        f.write("\n# an edit to a module ingest reads through the GPS readers\n")
    assert "ingest: done" in run_in(project_copy, *args).stderr


def test_an_edit_to_a_module_a_stage_does_not_import_leaves_it_cached(project_copy, make_clip, tmp_path):
    clip, out = make_clip(), tmp_path / "run"
    args = ("run", clip, "--out", out, "--until", "ingest")
    assert run_in(project_copy, *args).returncode == 0
    with (project_copy / "stages" / "simulate" / "servo.py").open("a") as f:
        f.write("\n# the simulator is not behind ingest\n")
    assert "ingest: unchanged, skipped" in run_in(project_copy, *args).stderr


def test_the_code_behind_a_stage_includes_its_indirect_imports():
    from pipeline.codehash import project_modules
    from stages import ingest

    files = {str(p.relative_to(PROJECT_ROOT)) for p in project_modules(Path(ingest.__file__))}
    assert {"stages/ingest.py", "stages/gps.py", "stages/artifacts.py", "stages/geodesy.py", "stages/__init__.py"} <= files
    assert not any(f.startswith("stages/simulate") or f.startswith("stages/fuse") for f in files)


def test_the_code_behind_a_stage_includes_what_it_imports_inside_a_function():
    """compare imports its recording and report inside run() (Rerun and matplotlib load only
    when it runs); an edit to either must still rerun it."""
    from pipeline.codehash import project_modules
    from pipeline.registry import BY_NAME

    files = {str(p.relative_to(PROJECT_ROOT)) for p in project_modules(Path(BY_NAME["compare"].module.__file__))}
    assert {"stages/compare/recording.py", "stages/compare/report.py"} <= files


# -- the command line itself ----------------------------------------------------------------------
@pytest.mark.parametrize(
    "args, fragment",
    [
        (["run"], "Missing argument"),
        (["run", ".", "--bogus"], "No such option: --bogus"),
        (["frobnicate"], "No such command"),
        (["stage", "ingest", ".", "--set", "no_equals_sign"], "--set expects FIELD=VALUE"),
        (["stage", "ingest", ".", "--set", "=3"], "--set expects FIELD=VALUE"),
        (["run", ".", "--until", "nosuch"], "unknown stage 'nosuch'"),
        (["stage", "nosuch", "."], "unknown stage 'nosuch'"),
    ],
    ids=["missing-argument", "unknown-option", "unknown-command", "set-without-equals", "set-without-field",
         "until-unknown", "stage-unknown"],
)  # fmt: skip
def test_command_line_mistakes_are_one_line(cli, args, fragment):
    assert_clean_failure(cli(*args), fragment)


def test_an_unknown_setting_of_a_stage_is_named(finished_run, cli):
    clip, out = finished_run
    assert_clean_failure(cli("--quiet", "stage", "ingest", out, "--set", "gps_margin=3"), "gps_margin", "unknown field")


def test_a_folder_of_the_users_own_is_not_taken_as_a_run_folder(make_clip, cli, tmp_path):
    out = tmp_path / "mine"
    (out / "ingest").mkdir(parents=True)
    (out / "ingest" / "notes.txt").write_text("my own notes")
    assert_clean_failure(cli("--quiet", "run", make_clip(), "--out", out), "mine", "not a run folder")
    assert (out / "ingest" / "notes.txt").read_text() == "my own notes"


# -- staleness is decided from the outputs on disk ------------------------------------------------
def test_a_stale_upstream_is_refused_even_after_run_json_is_lost(finished_run, cli):
    clip, out = finished_run
    assert cli("--quiet", "stage", "ingest", out, "--set", "gps_margin_s=0").code == 0
    (out / "run.json").unlink()
    assert_clean_failure(cli("--quiet", "stage", "simulate", out), "stage 'fuse' is stale", "earlier output of ingest")


def test_an_edit_to_a_file_a_setting_names_reruns_the_stage(finished_run, cli, tmp_path):
    clip, out = finished_run
    drive = tmp_path / "drive.csv"
    drive.write_text("t_s,x,y\n0,0,0\n5,25,0\n10,50,0\n")
    assert cli("--quiet", "stage", "simulate", out, "--set", f"trajectory={drive}").code == 0
    assert "simulate: unchanged, skipped" in cli("stage", "simulate", out).err
    drive.write_text("t_s,x,y\n0,0,0\n5,20,0\n10,40,0\n")
    assert "simulate: done" in cli("stage", "simulate", out).err


def test_outputs_of_a_removed_video_are_removed_and_not_fused(make_clip, cli, tmp_path):
    clip, out = make_clip(), tmp_path / "run"
    assert cli("--quiet", "run", clip, "--out", out, "--until", "track").code == 0
    scene = (clip / "scene.yaml").read_text()
    (clip / "scene.yaml").write_text("\n".join(line for line in scene.splitlines() if not line.startswith("video:")))
    result = cli("run", clip, "--out", out)
    assert result.code == 0, result.lines
    assert "track: removed its output of an earlier scene with a video" in result.err
    assert not (out / "track").exists()
    assert json.loads((out / "fuse" / "stats.json").read_text())["mode"] == "gps_only"


def test_a_video_stage_on_a_scene_without_video_is_refused_and_changes_nothing(finished_run, cli):
    clip, out = finished_run
    before = (out / "run.json").read_text()
    assert_clean_failure(cli("--quiet", "stage", "track", out), "scene.json", "no video", "'track' does not apply")
    assert (out / "run.json").read_text() == before
