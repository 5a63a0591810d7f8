"""The run folder: typed, atomic access to every stage's artifacts.

Every stage reads and writes through a :class:`Run`; no stage assembles paths itself. A stage's
outputs are written into a hidden staging folder and moved into place only when the stage
succeeds, so a killed or failed run never leaves a half-written stage folder that looks complete.
"""
from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
import zipfile
from contextlib import contextmanager
from dataclasses import asdict, dataclass, fields, is_dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Sequence

import numpy as np
from tqdm import tqdm

from stages.columns import Columns

Table = dict[str, np.ndarray]
"""A table is a mapping of column name to a 1-D array (numeric, or str for text columns)."""

FLOAT_FORMAT = "%.12g"  # 12 significant digits: 1e-10 deg in latitude, sub-micrometre in ENU


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


FILE_MODE = 0o666 & ~_umask()


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    tmp_path.chmod(FILE_MODE)  # mkstemp makes files private; artifacts are ordinary files
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        tmp_path.unlink(missing_ok=True)


def to_jsonable(obj: Any) -> Any:
    """Dataclasses, paths and numpy values as plain JSON types."""
    if is_dataclass(obj) and not isinstance(obj, type):
        return to_jsonable(asdict(obj))
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if hasattr(obj, "isoformat"):
        return obj.isoformat()
    return obj


def write_json(path: Path, obj: Any) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(to_jsonable(obj), indent=2) + "\n")
    return path


def read_json(path: Path) -> Any:
    return json.loads(path.read_text())


def _format_cell(value: Any) -> str:
    if isinstance(value, (float, np.floating)):
        return "" if np.isnan(value) else FLOAT_FORMAT % value
    return str(value)


def write_table(path: Path, table: Mapping[str, Sequence | np.ndarray]) -> Path:
    """Write columns of equal length as a CSV file with a header row."""
    names = list(table)
    columns = [np.asarray(table[n]) for n in names]
    lengths = {len(c) for c in columns}
    if len(lengths) > 1:
        raise ValueError(f"{path.name}: columns of unequal length {sorted(lengths)}")
    with atomic_path(path) as tmp, tmp.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(names)
        for row in zip(*columns):
            writer.writerow([_format_cell(v) for v in row])
    return path


def _column(values: list[str]) -> np.ndarray:
    try:
        return np.array([float(v) if v != "" else np.nan for v in values])
    except ValueError:
        return np.array(values, dtype=str)


def read_table(path: Path) -> Table:
    """Read a CSV with a header row; numeric columns become float arrays, others str arrays."""
    with Path(path).open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ValueError(f"{path}: empty table")
    header = [h.strip() for h in rows[0]]
    body = [r for r in rows[1:] if r]
    if any(len(r) != len(header) for r in body):
        raise ValueError(f"{path}: a row has a different number of columns than the header")
    return {name: _column([r[i].strip() for r in body]) for i, name in enumerate(header)}


@contextmanager
def damaged_artifact(path: Path, remedy: str = "re-run the stage that wrote it") -> Iterator[None]:
    """An artifact that does not parse (edited by hand, damaged on disk) as an input error."""
    from stages.errors import InputError

    try:
        yield
    except (ValueError, KeyError, EOFError, OSError, zipfile.BadZipFile) as exc:  # pydantic's errors are ValueErrors
        first_line = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(path, f"damaged ({first_line}); {remedy}") from None


class Run:
    """A run folder: ``<root>/<stage>/<artifact>`` plus ``run.json`` and ``scene.json``."""

    MANIFEST = "run.json"
    SCENE = "scene.json"

    def __init__(self, root: str | Path, quiet: bool = False):
        self.root = Path(root)
        self.quiet = quiet
        self._staging: dict[str, Path] = {}

    def __repr__(self) -> str:
        return f"Run({str(self.root)!r})"

    def progress(self, iterable: Iterable, total: int | None = None, desc: str = "") -> Iterable:
        """A progress bar over ``iterable`` on stderr, silent when the run is quiet."""
        return tqdm(iterable, total=total or None, desc=desc, disable=self.quiet, leave=False, dynamic_ncols=True)

    # -- folders -------------------------------------------------------------------------------
    def dir(self, stage: str) -> Path:
        """The folder a stage's artifacts live in (its staging folder while it is being written)."""
        return self._staging.get(stage, self.root / stage)

    def path(self, stage: str, name: str) -> Path:
        return self.dir(stage) / name

    def has(self, stage: str, name: str) -> bool:
        return self.path(stage, name).exists()

    @contextmanager
    def writing(self, stage: str) -> Iterator[Path]:
        """Stage a stage's outputs; replace the stage folder only if the block succeeds.

        The previous folder survives anything that stops the block (an error, Ctrl-C, SIGTERM,
        kill -9, a full disk): it is renamed aside only once the new one is complete, and
        :meth:`recover` puts it back if the process dies between the two renames."""
        if stage in self._staging:
            raise RuntimeError(f"the '{stage}' stage is already being written")
        final, staging, retired = self._stage_folders(stage)
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir(parents=True)
        self._staging[stage] = staging
        try:
            yield staging
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        finally:
            self._staging.pop(stage, None)
        shutil.rmtree(retired, ignore_errors=True)
        if final.exists():
            final.rename(retired)
        staging.rename(final)
        shutil.rmtree(retired, ignore_errors=True)

    def _stage_folders(self, stage: str) -> tuple[Path, Path, Path]:
        """The stage's folder, its staging folder and where the previous one waits to be removed."""
        return self.root / stage, self.root / f".{stage}.partial", self.root / f".{stage}.old"

    def recover(self) -> None:
        """Undo what a killed process left: a staging folder is dropped, and a previous output that
        was renamed aside while its replacement had not yet moved in is put back."""
        for leftover in self.root.glob(".*.*"):
            final, staging, retired = self._stage_folders(leftover.name[1:].rsplit(".", 1)[0])
            if leftover == retired and not final.exists():
                retired.rename(final)
            elif leftover in (staging, retired):
                shutil.rmtree(leftover, ignore_errors=True)

    # -- typed access --------------------------------------------------------------------------
    def write_table(self, stage: str, name: str, table: Mapping[str, Sequence | np.ndarray]) -> Path:
        return write_table(self.path(stage, name), table)

    def read_table(self, stage: str, name: str) -> Table:
        path = self.require(stage, name)
        with damaged_artifact(path):
            return read_table(path)

    def write_json(self, stage: str, name: str, obj: Any) -> Path:
        return write_json(self.path(stage, name), obj)

    def read_json(self, stage: str, name: str) -> Any:
        path = self.require(stage, name)
        with damaged_artifact(path):
            return read_json(path)

    def write_npz(self, stage: str, name: str, **arrays: np.ndarray) -> Path:
        path = self.path(stage, name)
        with atomic_path(path) as tmp:
            with tmp.open("wb") as f:
                np.savez_compressed(f, **arrays)
        return path

    def read_npz(self, stage: str, name: str) -> dict[str, np.ndarray]:
        path = self.require(stage, name)
        with damaged_artifact(path), np.load(path) as data:
            return {k: data[k] for k in data.files}

    def require(self, stage: str, name: str) -> Path:
        """The path of an artifact another stage must have written, or a clear error."""
        from stages.errors import InputError

        path = self.path(stage, name)
        if not path.exists():
            raise InputError(path, f"missing; run the '{stage}' stage first")
        return path

    # -- the scene the run was started from ----------------------------------------------------
    def scene(self):
        """The validated scene (inputs and vehicles) this run was started from."""
        from stages.errors import InputError
        from stages.scene import load_scene_json

        path = self.root / self.SCENE
        if not path.exists():
            raise InputError(path, "missing; start the run with 'reenact run CLIP_OR_SCENE'")
        with damaged_artifact(path, "start the run again with 'reenact run CLIP_OR_SCENE'"):
            return load_scene_json(path)


# -- the artifacts stages hand each other: one typed reader and writer each --------------------
def _columns(table: Table, path: Path, names: Iterable[str]) -> None:
    from stages.errors import InputError

    missing = sorted(set(names) - set(table))
    if missing:
        raise InputError(path, f"missing column(s) {missing}; re-run the stage that wrote it")


def write_frame_times(run: Run, t_s: np.ndarray) -> None:
    """``ingest/frames.csv``: every frame's presentation time, seconds from the first."""
    run.write_table("ingest", "frames.csv", {"frame": np.arange(len(t_s)), "t_s": t_s})


def read_frame_times(run: Run) -> np.ndarray:
    table = run.read_table("ingest", "frames.csv")
    _columns(table, run.path("ingest", "frames.csv"), ("t_s",))
    return table["t_s"]


@dataclass(frozen=True)
class CameraRecord:
    """``ingest/camera.json``: the camera file resolved. Intrinsics are pixels in OpenCV's
    convention; a GPS-only run has no image (width 0) but a mount and maybe an antenna."""

    calibrated: bool
    vehicle_from_cam: np.ndarray
    """4x4 pose of the camera (OpenCV axes) in the vehicle frame."""
    gps_antenna_m: np.ndarray | None
    model: str = "PINHOLE"
    width: int = 0
    height: int = 0
    fx: float = float("nan")
    fy: float = float("nan")
    cx: float = float("nan")
    cy: float = float("nan")
    distortion: tuple[float, ...] = ()
    hood_mask_rows: int = 0


def write_camera(run: Run, record: Mapping[str, Any]) -> None:
    """The camera file's fields as resolved by ingest (a superset of :class:`CameraRecord`)."""
    run.write_json("ingest", "camera.json", record)


def read_camera(run: Run) -> CameraRecord:
    data = run.read_json("ingest", "camera.json")
    with damaged_artifact(run.path("ingest", "camera.json")):
        antenna = data.get("gps_antenna_m")
        known = {f: data[f] for f in ("model", "width", "height", "fx", "fy", "cx", "cy", "hood_mask_rows") if f in data}
        return CameraRecord(
            calibrated=bool(data["calibrated"]),
            vehicle_from_cam=np.asarray(data["vehicle_from_cam"], float).reshape(4, 4),
            gps_antenna_m=None if antenna is None else np.asarray(antenna, float).reshape(3),
            distortion=tuple(data.get("distortion", ())),
            **known,
        )


GPS_COLUMNS = ("t_s", "lat", "lon", "alt", "e", "n", "u", "hdop", "fix", "speed", "course")
"""``ingest/gps.csv``: video time, WGS84 degrees and metres, ENU metres, HDOP, fix quality, speed
over ground (m/s) and course (degrees clockwise from north); NaN where the log gives none."""


def write_gps_table(run: Run, table: Mapping[str, np.ndarray]) -> None:
    run.write_table("ingest", "gps.csv", {c: table[c] for c in GPS_COLUMNS})


def read_gps_table(run: Run) -> Table:
    table = run.read_table("ingest", "gps.csv")
    _columns(table, run.path("ingest", "gps.csv"), GPS_COLUMNS)
    return table


@dataclass(frozen=True)
class KeyframePoses(Columns):
    """``sfm/poses.csv``: each registered keyframe's ``cam_from_world`` (COLMAP's convention,
    OpenCV camera axes) in its model's frame, as COLMAP's quaternion and translation."""

    frame: np.ndarray
    t_s: np.ndarray
    model: np.ndarray
    q_wxyz: np.ndarray
    """(k, 4) unit quaternions, scalar first."""
    translation: np.ndarray
    """(k, 3) in model units."""

    @property
    def cam_from_world(self) -> np.ndarray:
        from stages.geometry import pose_from_quaternion

        return pose_from_quaternion(self.q_wxyz, self.translation)

    def of_model(self, model: int) -> "KeyframePoses":
        return self.take(self.model == model)

    @classmethod
    def concatenate(cls, parts: Sequence["KeyframePoses"]) -> "KeyframePoses":
        return cls(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(cls)))


POSE_COLUMNS = ("frame", "t_s", "model", "qw", "qx", "qy", "qz", "tx", "ty", "tz")


def write_keyframe_poses(run: Run, poses: KeyframePoses) -> None:
    columns = (poses.frame, poses.t_s, poses.model, *np.reshape(poses.q_wxyz, (-1, 4)).T, *np.reshape(poses.translation, (-1, 3)).T)
    run.write_table("sfm", "poses.csv", dict(zip(POSE_COLUMNS, columns)))


def read_keyframe_poses(run: Run) -> KeyframePoses:
    table = run.read_table("sfm", "poses.csv")
    _columns(table, run.path("sfm", "poses.csv"), POSE_COLUMNS[3:] + ("t_s",))
    n = len(table["t_s"])
    return KeyframePoses(
        frame=table["frame"].astype(int) if "frame" in table else np.full(n, -1),
        t_s=table["t_s"],
        model=table["model"].astype(int) if "model" in table else np.zeros(n, int),
        q_wxyz=np.column_stack([table[c] for c in ("qw", "qx", "qy", "qz")]).reshape(n, 4),
        translation=np.column_stack([table[c] for c in ("tx", "ty", "tz")]).reshape(n, 3),
    )
