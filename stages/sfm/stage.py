"""SfM: camera poses of keyframes by COLMAP structure from motion (paper sec. 6.2).

Keyframes are chosen by parallax of the KLT tracks (a standstill adds none). The tracks become
COLMAP keypoints, and matches between every pair of keyframes within ``match_window`` of each
other along the tracks; COLMAP verifies the pairs geometrically (RANSAC, which also rejects the
tracks on moving cars) and maps them, incrementally or globally. ``matcher: sift`` instead runs
COLMAP's own SIFT extraction and sequential matching on the same keyframes, as a baseline.

Writes ``sfm/database.db``, ``sfm/model/<k>/`` (COLMAP binary models, largest first),
``sfm/poses.csv`` (frame, t_s, model, qw, qx, qy, qz, tx, ty, tz as cam_from_world).
"""
from __future__ import annotations

import os
import shutil
import time
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Iterator, Literal

import cv2
import numpy as np
import pycolmap
from pydantic import Field, PositiveFloat, PositiveInt
from tqdm import tqdm

from stages.artifacts import Run
from stages.config import Fraction, OpenAngle, stage_config
from stages.errors import InputError
from stages.video import iter_frames
from stages.workers import worker_pool

STAGE = "sfm"
# COLMAP puts the centre of the top-left pixel at (0.5, 0.5); OpenCV (KLT, camera files) at (0, 0).
COLMAP_FROM_OPENCV_PX = 0.5


@stage_config
class SfmConfig:
    mapper: Literal["incremental", "global"] = "incremental"
    matcher: Literal["klt", "sift"] = "klt"
    keyframe_parallax_px: PositiveFloat = 8.0
    """A new keyframe when the tracks' median displacement since the last keyframe reaches this.
    In open country the median is set by far points while near ones die within a few frames;
    at 12 px the curvy_road model broke (8.5% of path) unless the initial pair was lucky, at
    8 px every initial pair tried gave 0.30-0.34% (intersection and rear_end 0.2% at both)."""
    keyframe_min_overlap: Fraction = 0.5
    """... or when fewer than this fraction of the tracks joining the last two keyframes remain."""
    match_window: PositiveInt = 6
    """Keyframes matched with each of the next ``match_window`` keyframes sharing its tracks."""
    min_pair_matches: Annotated[int, Field(ge=5)] = 30
    """Fewest shared tracks of a keyframe pair written as matches (a relative pose needs five)."""
    init_max_forward_motion: Fraction = 1.0
    """COLMAP's limit on how much of an initial pair's baseline lies along the view; a dashcam
    moves along its optical axis, and COLMAP's default (0.95) rejects every such pair."""
    init_min_tri_angle_deg: OpenAngle = 8.0
    """Smallest median triangulation angle of the initial pair (COLMAP's default is 16)."""
    max_reprojection_error_px: PositiveFloat = 1.0
    """Largest reprojection error of a kept point; matched to KLT's sub-pixel tracks (COLMAP's
    4 px suits SIFT, and lets wrong points through on a low-texture country road)."""
    registration_max_error_px: PositiveFloat = 4.0
    """Largest reprojection error of an inlier when registering a keyframe (its first pose
    estimate, before bundle adjustment). At 1 px curvy_road split into five models (the
    points a new keyframe sees have drifted by 1-4 px until bundle adjustment); at 2 px into
    overlapping wrong ones; at 4 px, with points still filtered at 1 px, one model."""
    min_tri_angle_deg: OpenAngle = 0.5
    """Smallest triangulation angle of a created or kept point (COLMAP's 1.5 discards the far
    points that carry the scale along a straight road: curvy_road 0.30% of path at 0.5,
    0.54% at 1.5)."""
    init_pair_candidates: PositiveInt = 2
    """Initial pairs tried: COLMAP's own choice, then early wide pairs (``early_init_pairs``);
    the model explaining the most observations wins (``model_support``). Each costs a full
    mapping; the extra ones run alongside in worker processes (intersection's sfm stage: 55 s
    for two one after the other, 28 s side by side on two cores). With 12 px keyframes COLMAP's pick
    broke curvy_road (8.5% of path) and the early pair gave 0.31%; with 10 px the widest early
    pair, (1, 7), broke too (4.2%) and only a third, (2, 8), was sound (0.41%; 86 s at 3)."""
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0
    """COLMAP's random seed, for reproducible models (a non-negative C int)."""
    threads: PositiveInt = 1
    """COLMAP's threads. One makes a model reproducible: multithreaded bundle adjustment gave a
    different model on every run with the same seed (curvy_road: 4.8% then 0.63% of path)."""


@dataclass
class SfmResult:
    mapper: str
    matcher: str
    frames: int
    keyframes: int
    registered: int
    """Keyframes registered in the largest model."""
    registered_fraction: float
    models: list[int] = field(default_factory=list)
    """Registered keyframes per model, largest first."""
    points3d: int = 0
    mean_reprojection_error_px: float = float("nan")
    inlier_ratio: float = float("nan")
    """Verified inlier matches over all matches written (outlier tracks, e.g. moving cars)."""
    verified_pairs: int = 0
    matching_s: float = 0.0
    mapping_s: float = 0.0
    seconds_per_keyframe: float = 0.0
    camera_refined: bool = False
    """The focal length was refined because the camera file gave only a field-of-view guess."""


@dataclass(frozen=True)
class TrackTable:
    """KLT observations grouped by frame."""

    track_id: np.ndarray
    frame: np.ndarray
    xy: np.ndarray
    starts: np.ndarray
    """Index of each frame's first observation (observations sorted by frame, then track)."""

    @classmethod
    def from_npz(cls, data: dict[str, np.ndarray], frames: int) -> "TrackTable":
        order = np.lexsort((data["track_id"], data["frame"]))
        frame = data["frame"][order]
        xy = np.column_stack([data["x"], data["y"]])[order].astype(np.float64)
        return cls(data["track_id"][order], frame, xy, np.searchsorted(frame, np.arange(frames + 1)))

    def at(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        s, e = self.starts[frame], self.starts[frame + 1]
        return self.track_id[s:e], self.xy[s:e]


def select_keyframes(tracks: TrackTable, frames: int, cfg: SfmConfig) -> list[int]:
    """Frames where the tracks have moved ``keyframe_parallax_px`` since the last keyframe, or
    where the tracks linking the last two keyframes are dying out (and the view has moved).

    Monocular scale passes from one keyframe pair to the next only through points seen in both,
    so a keyframe is placed before too few of the tracks that join the previous keyframe to the
    last survive. Counting only those tracks, not all of the last keyframe's, ignores corners
    that die within a frame or two of being seeded (near road at speed), which link nothing.
    """
    keyframes = [0]
    last_ids, last_xy = tracks.at(0)
    linking = last_ids
    for k in range(1, frames):
        ids, xy = tracks.at(k)
        common, i_last, i_now = np.intersect1d(last_ids, ids, assume_unique=True, return_indices=True)
        parallax = float(np.median(np.linalg.norm(xy[i_now] - last_xy[i_last], axis=1))) if len(common) else np.inf
        surviving = np.count_nonzero(np.isin(linking, common, assume_unique=True)) / max(len(linking), 1)
        links_dying = surviving < cfg.keyframe_min_overlap and parallax >= cfg.keyframe_parallax_px / 3
        if parallax >= cfg.keyframe_parallax_px or links_dying:
            keyframes.append(k)
            linking = common
            last_ids, last_xy = ids, xy
    return keyframes


def colmap_camera(camera: dict) -> pycolmap.Camera:
    """The camera file as a COLMAP camera (params in COLMAP's order for the model)."""
    fx, fy, cx, cy = camera["fx"], camera["fy"], camera["cx"] + COLMAP_FROM_OPENCV_PX, camera["cy"] + COLMAP_FROM_OPENCV_PX
    model = camera["model"]
    focal = [fx] if model.startswith("SIMPLE") or model == "RADIAL" else [fx, fy]
    params = focal + [cx, cy] + list(camera["distortion"])
    return pycolmap.Camera(
        camera_id=1, model=model, width=camera["width"], height=camera["height"], params=params,
        has_prior_focal_length=bool(camera["calibrated"]),
    )  # fmt: skip


def image_name(frame: int) -> str:
    return f"frame_{frame:06d}.png"


def write_images_and_rig(db: pycolmap.Database, camera: pycolmap.Camera, keyframes: list[int]) -> None:
    """One camera, one rig, and an image with its frame per keyframe (COLMAP >= 3.12 data model)."""
    db.write_camera(camera, use_camera_id=True)
    rig = pycolmap.Rig(rig_id=1)
    rig.add_ref_sensor(pycolmap.sensor_t(pycolmap.SensorType.CAMERA, camera.camera_id))
    db.write_rig(rig, use_rig_id=True)
    for image_id, k in enumerate(keyframes, start=1):
        image = pycolmap.Image(name=image_name(k), camera_id=camera.camera_id, image_id=image_id)
        db.write_image(image, use_image_id=True)
        frame = pycolmap.Frame(rig_id=1, frame_id=image_id)
        frame.add_data_id(image.data_id)
        db.write_frame(frame, use_frame_id=True)


def seeded_two_view_options(seed: int) -> pycolmap.TwoViewGeometryOptions:
    """Two-view RANSAC with a fixed seed: COLMAP's default (-1) seeds it from the clock."""
    options = pycolmap.TwoViewGeometryOptions()
    options.ransac.random_seed = seed
    return options


def write_klt_matches(db_path: Path, camera: pycolmap.Camera, tracks: TrackTable, keyframes: list[int], cfg: SfmConfig) -> int:
    """KLT observations as keypoints; matches between keyframes within the window along tracks."""
    per_key = [tracks.at(k) for k in keyframes]
    pairs = 0
    with pycolmap.Database.open(str(db_path)) as db:
        write_images_and_rig(db, camera, keyframes)
        for image_id, (_, xy) in enumerate(per_key, start=1):
            db.write_keypoints(image_id, (xy + COLMAP_FROM_OPENCV_PX).astype(np.float32))
        for i in range(len(keyframes)):
            for j in range(i + 1, min(i + 1 + cfg.match_window, len(keyframes))):
                _, a, b = np.intersect1d(per_key[i][0], per_key[j][0], assume_unique=True, return_indices=True)
                if len(a) >= cfg.min_pair_matches:
                    db.write_matches(i + 1, j + 1, np.column_stack([a, b]).astype(np.uint32))
                    pairs += 1
    pycolmap.geometric_verification(
        str(db_path), pycolmap.GeometricVerifierOptions(), pycolmap.ExistingMatchedPairingOptions(),
        seeded_two_view_options(cfg.seed),
    )  # fmt: skip
    return pairs


def write_sift_matches(db_path: Path, image_dir: Path, camera: pycolmap.Camera, video: Path, keyframes: list[int], cfg: SfmConfig) -> int:
    """COLMAP's SIFT on the keyframe images, matched sequentially over the same window."""
    wanted = set(keyframes)
    image_dir.mkdir(parents=True, exist_ok=True)
    for k, frame in enumerate(iter_frames(video)):
        if k in wanted:
            cv2.imwrite(str(image_dir / image_name(k)), frame)
    reader = pycolmap.ImageReaderOptions(camera_model=camera.model.name, camera_params=",".join(map(str, camera.params)))
    pycolmap.extract_features(str(db_path), str(image_dir), [image_name(k) for k in keyframes], pycolmap.CameraMode.SINGLE, reader)
    pycolmap.match_sequential(
        str(db_path), pycolmap.FeatureMatchingOptions(), pycolmap.SequentialPairingOptions(overlap=cfg.match_window),
        seeded_two_view_options(cfg.seed),
    )
    return len(keyframes)


def map_database(
    db_path: Path, image_dir: Path, out_dir: Path, cfg: SfmConfig, bar: tqdm, log_path: Path
) -> dict[int, pycolmap.Reconstruction]:
    """Run the chosen mapper; intrinsics stay fixed for a calibrated camera (see notes: forward
    motion with focal refinement switched on fails to register beyond the initial pair)."""
    pycolmap.set_random_seed(cfg.seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    if cfg.mapper == "incremental":
        return map_incremental(db_path, image_dir, out_dir, cfg, bar, log_path)
    options = pycolmap.GlobalPipelineOptions(min_model_size=3, random_seed=cfg.seed, num_threads=cfg.threads)
    options.mapper.num_threads = cfg.threads
    options.mapper.bundle_adjustment.refine_focal_length = False
    options.mapper.bundle_adjustment.refine_extra_params = False
    options.mapper.bundle_adjustment.refine_principal_point = False
    return pycolmap.global_mapping(str(db_path), str(image_dir), str(out_dir), options)


def incremental_options(cfg: SfmConfig, init_pair: tuple[int, int] | None) -> pycolmap.IncrementalPipelineOptions:
    """COLMAP's incremental mapper set up for calibrated KLT tracks along a drive."""
    options = pycolmap.IncrementalPipelineOptions(
        extract_colors=False, multiple_models=init_pair is None, min_model_size=3, random_seed=cfg.seed, num_threads=cfg.threads
    )
    if init_pair is not None:  # a forced pair would seed every further model too
        options.init_image_id1, options.init_image_id2 = init_pair
    # Registering from 2D-2D matches alone took 190 of curvy_road's 206 s and placed a stretch
    # of far-field keyframes 3-5 deg off; a keyframe that PnP cannot place starts a new model.
    options.structure_less_registration_fallback = False
    options.mapper.num_threads = cfg.threads
    options.ba_refine_focal_length = options.ba_refine_extra_params = options.ba_refine_principal_point = False
    options.mapper.abs_pose_refine_focal_length = options.mapper.abs_pose_refine_extra_params = False
    options.mapper.init_max_forward_motion = cfg.init_max_forward_motion
    options.mapper.init_min_tri_angle = cfg.init_min_tri_angle_deg
    options.mapper.abs_pose_max_error = cfg.registration_max_error_px
    options.mapper.filter_max_reproj_error = cfg.max_reprojection_error_px
    options.mapper.filter_min_tri_angle = options.triangulation.min_angle = cfg.min_tri_angle_deg
    # Near-road KLT tracks die within a few frames and often link just two keyframes; they are
    # the points that fix the scale (curvy_road, 12 px keyframes: 1.5% of path without, 0.83% with).
    options.triangulation.ignore_two_view_tracks = False
    return options


def early_init_pairs(db_path: Path, cfg: SfmConfig) -> list[tuple[int, int]]:
    """Well-conditioned initial pairs at the start of the drive: from each of the first
    keyframes, the widest verified calibrated pair (essential matrix) that still keeps
    COLMAP's ``init_min_num_inliers``; a wide baseline gives the initial points depth."""
    min_inliers = pycolmap.IncrementalMapperOptions().init_min_num_inliers
    with pycolmap.Database.open(str(db_path)) as db:
        pair_ids, geometries = db.read_two_view_geometries()
    widest: dict[int, int] = {}
    for pair_id, geometry in zip(pair_ids, geometries):
        i, j = pycolmap.pair_id_to_image_pair(pair_id)
        calibrated = geometry.config == pycolmap.TwoViewGeometryConfiguration.CALIBRATED
        if calibrated and len(geometry.inlier_matches) >= min_inliers:
            widest[i] = max(widest.get(i, j), j)
    return [(i, widest[i]) for i in sorted(widest)[: max(cfg.init_pair_candidates - 1, 0)]]


def model_support(models: dict[int, pycolmap.Reconstruction]) -> tuple[int, int]:
    """How much of the data a candidate's largest model explains: keyframes registered, then
    observations kept within the reprojection limit. A model that bent at a weak stretch keeps
    fewer tracks consistent (curvy_road, 10 px keyframes: COLMAP's pick 21.7k observations and
    8.4% of path; early pairs 26.6-26.8k and 0.31-0.44%)."""
    if not models:
        return 0, 0
    best = max(models.values(), key=lambda r: r.num_reg_images())
    return best.num_reg_images(), best.compute_num_observations()


def map_incremental(
    db_path: Path, image_dir: Path, out_dir: Path, cfg: SfmConfig, bar: tqdm, log_path: Path
) -> dict[int, pycolmap.Reconstruction]:
    """Incremental mapping from each candidate initial pair; the best-supported result is kept.

    The model COLMAP grows depends strongly on its initial pair where the geometry is weak
    (curvy_road at 12 px keyframes: 8.5% of path from COLMAP's pick, 0.31% from an early one);
    only internal evidence chooses, never ground truth or GPS. COLMAP's own pair is mapped here
    (with the progress bar), the others alongside in worker processes, each on ``threads``.
    """
    candidates = [None, *early_init_pairs(db_path, cfg)]
    bar.set_description(f"sfm: incremental mapping from {len(candidates)} initial pairs")
    workers = max(1, min(len(candidates) - 1, (os.cpu_count() or 1) - 1))
    with worker_pool(workers, preload=("pycolmap",)) if len(candidates) > 1 else nullcontext() as pool:
        alongside = [
            pool.apply_async(map_from_pair, (db_path, image_dir, out_dir / str(k), cfg, pair, log_path))
            for k, pair in enumerate(candidates[1:], 1)
        ]
        map_from_pair(db_path, image_dir, out_dir / "0", cfg, None, None, bar)
        for job in alongside:
            job.get()
    found = [read_models(out_dir / str(k)) for k in range(len(candidates))]
    return max(found, key=model_support)  # the first of equals: COLMAP's own pair


def map_from_pair(
    db_path: Path, image_dir: Path, out_dir: Path, cfg: SfmConfig, init_pair: tuple[int, int] | None,
    log_path: Path | None, bar: tqdm | None = None,
) -> None:  # fmt: skip
    """One incremental mapping, its models written to ``out_dir/<k>`` (a Reconstruction does not
    pickle back from a worker process); in a worker, COLMAP logs to its own file beside ``log_path``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    pycolmap.set_random_seed(cfg.seed)
    progress = {} if bar is None else {"initial_image_pair_callback": lambda: bar.update(2), "next_image_callback": bar.update}
    with colmap_log(log_path) if log_path is not None else nullcontext():
        pycolmap.incremental_mapping(str(db_path), str(image_dir), str(out_dir), incremental_options(cfg, init_pair), **progress)


def read_models(out_dir: Path) -> dict[int, pycolmap.Reconstruction]:
    return {int(d.name): pycolmap.Reconstruction(str(d)) for d in out_dir.iterdir() if d.is_dir() and d.name.isdigit()}


def refine_intrinsics(rec: pycolmap.Reconstruction) -> None:
    """For a camera known only by a field-of-view guess: bundle adjustment with the focal free."""
    options = pycolmap.BundleAdjustmentOptions(refine_focal_length=True, refine_extra_params=False, refine_principal_point=False)
    pycolmap.bundle_adjustment(rec, options)


def inlier_ratio(db_path: Path) -> tuple[float, int]:
    with pycolmap.Database.open(str(db_path)) as db:
        matches = sum(len(m) for m in db.read_all_matches()[1]) if db.num_matches() else 0
        inliers = db.num_inlier_matches()
        verified = db.num_verified_image_pairs()
    return (inliers / matches if matches else float("nan")), verified


def pose_rows(models: list[pycolmap.Reconstruction], frame_of: dict[str, int], frames_t: np.ndarray) -> dict[str, list]:
    rows: dict[str, list] = {k: [] for k in ("frame", "t_s", "model", "qw", "qx", "qy", "qz", "tx", "ty", "tz")}
    for model_id, rec in enumerate(models):
        for image in sorted(rec.images.values(), key=lambda im: frame_of[im.name]):
            if not image.has_pose:
                continue
            pose = image.cam_from_world()
            qx, qy, qz, qw = pose.rotation.quat
            frame = frame_of[image.name]
            for key, value in zip(rows, (frame, frames_t[frame], model_id, qw, qx, qy, qz, *pose.translation)):
                rows[key].append(value)
    return rows


@contextmanager
def colmap_log(path: Path) -> Iterator[None]:
    """Send COLMAP's (glog) messages to ``path`` instead of the terminal.

    Only the INFO file is written (it holds every severity); glog names files by base, time and
    process, so WARNING and ERROR files with the same base would collide with it.
    """
    levels = (pycolmap.logging.INFO, pycolmap.logging.WARNING, pycolmap.logging.ERROR)
    saved = pycolmap.logging.logtostderr, pycolmap.logging.alsologtostderr, pycolmap.logging.stderrthreshold
    pycolmap.logging.logtostderr = pycolmap.logging.alsologtostderr = False
    pycolmap.logging.stderrthreshold = 3  # FATAL only
    for level, base in zip(levels, (str(path) + ".", "", "")):
        pycolmap.logging.set_log_destination(level, base)
    try:
        yield
    finally:
        for level in levels:
            pycolmap.logging.set_log_destination(level, "")  # close the file; a rerun opens its own
        pycolmap.logging.logtostderr, pycolmap.logging.alsologtostderr, pycolmap.logging.stderrthreshold = saved


def run(run: Run, cfg: SfmConfig) -> SfmResult:
    with colmap_log(run.dir(STAGE) / "colmap.log"):
        return _run(run, cfg)


def _run(run: Run, cfg: SfmConfig) -> SfmResult:
    camera_file = run.read_json("ingest", "camera.json")
    frames_t = run.read_table("ingest", "frames.csv")["t_s"]
    tracks = TrackTable.from_npz(run.read_npz("track", "tracks.npz"), len(frames_t))
    keyframes = select_keyframes(tracks, len(frames_t), cfg)
    if len(keyframes) < 3:
        raise InputError(
            run.scene().video, f"no parallax: the tracks never moved {cfg.keyframe_parallax_px} px (only {len(keyframes)} keyframe(s)); the camera did not move"
        )
    out = run.dir(STAGE)
    db_path = out / "database.db"
    camera = colmap_camera(camera_file)
    start = time.perf_counter()
    if cfg.matcher == "klt":
        image_dir = out / "mapper" / "no_images"  # KLT keypoints need no images; COLMAP wants a folder
        image_dir.mkdir(parents=True)
        write_klt_matches(db_path, camera, tracks, keyframes, cfg)
    else:
        image_dir = out / "images"
        write_sift_matches(db_path, image_dir, camera, run.scene().video, keyframes, cfg)
    matching_s = time.perf_counter() - start
    start = time.perf_counter()
    with run.progress(None, len(keyframes), f"sfm: {cfg.mapper} mapping") as bar:
        found = map_database(db_path, image_dir, out / "mapper", cfg, bar, out / "colmap.log")
    models = sorted(found.values(), key=lambda r: r.num_reg_images(), reverse=True)
    if not camera_file["calibrated"]:
        for rec in models:
            refine_intrinsics(rec)
    mapping_s = time.perf_counter() - start
    shutil.rmtree(out / "mapper", ignore_errors=True)
    for model_id, rec in enumerate(models):
        (out / "model" / str(model_id)).mkdir(parents=True, exist_ok=True)
        rec.write(str(out / "model" / str(model_id)))
    frame_of = {image_name(k): k for k in keyframes}
    run.write_table(STAGE, "poses.csv", pose_rows(models, frame_of, frames_t))
    ratio, verified = inlier_ratio(db_path)
    registered = models[0].num_reg_images() if models else 0
    return SfmResult(
        mapper=cfg.mapper,
        matcher=cfg.matcher,
        frames=len(frames_t),
        keyframes=len(keyframes),
        registered=registered,
        registered_fraction=registered / len(keyframes),
        models=[r.num_reg_images() for r in models],
        points3d=sum(r.num_points3D() for r in models),
        mean_reprojection_error_px=float(models[0].compute_mean_reprojection_error()) if models else float("nan"),
        inlier_ratio=ratio,
        verified_pairs=verified,
        matching_s=matching_s,
        mapping_s=mapping_s,
        seconds_per_keyframe=(matching_s + mapping_s) / len(keyframes),
        camera_refined=not camera_file["calibrated"],
    )
