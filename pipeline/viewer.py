"""``reenact view``: a run's recording in the Rerun viewer, through rerun-sdk's own functions."""
from __future__ import annotations

import time
from pathlib import Path

from stages.errors import InputError

RECORDING = Path("compare") / "recording.rrd"


def open_recording(run_dir: Path, web: bool) -> None:
    """The native viewer (spawned; this returns at once), or the web viewer served from here
    until Ctrl-C (the viewer's page reads the recording from this process)."""
    path = Path(run_dir) / RECORDING
    if not path.is_file():
        raise InputError(path, "no recording; run the compare stage first ('reenact stage compare RUN')")
    import rerun as rr

    rec = rr.RecordingStream("reenact")
    if not web:
        rec.spawn()
        rec.log_file_from_path(path)
        rec.flush()
        return
    uri = rec.serve_grpc()
    rr.serve_web_viewer(connect_to=uri)
    rec.log_file_from_path(path)
    while True:  # Ctrl-C ends it (main turns it into 'reenact: interrupted')
        time.sleep(1)
