"""A synthetic street seen by a forward-moving camera: exact KLT-like tracks from known geometry."""
from __future__ import annotations

import numpy as np

from stages.artifacts import Run, write_camera, write_frame_times, write_json
from stages.camera import CameraSpec, Mount
from stages.ingest import camera_record
from stages.geometry import invert, pose, rotation_z, transform_points

WIDTH, HEIGHT, FX = 640, 360, 400.0


def street_points(rng, length_m=120.0):
    """Road surface, two facades and a few poles along the x axis."""
    n = 6000
    x = rng.uniform(-5, length_m, n)
    kind = rng.integers(0, 3, n)
    y = np.where(kind == 0, rng.uniform(-4, 4, n), np.where(kind == 1, -7.0, 7.0) + rng.normal(0, 0.05, n))
    z = np.where(kind == 0, 0.0, rng.uniform(0, 10, n))
    return np.column_stack([x, y, z])


def camera_path(frames: int, speed_m_s: float = 8.0, fps: float = 30.0, stop=None):
    """world_from_cam poses of a dashcam on a gently curving path; ``stop`` = (start, end) frames."""
    t = np.arange(frames) / fps
    v = np.full(frames, speed_m_s)
    if stop is not None:
        v[stop[0] : stop[1]] = 0.0
    s = np.concatenate([[0.0], np.cumsum(v[1:] / fps)])
    yaw = 0.08 * np.sin(s / 25.0)
    xy = np.column_stack([s, 2.0 * (1 - np.cos(s / 25.0))])
    world_from_vehicle = pose(rotation_z(yaw), np.column_stack([xy, np.zeros(frames)]))
    vehicle_from_cam = Mount(position_m=(1.8, 0.0, 1.3), rpy_deg=(0.0, 3.0, 0.0)).vehicle_from_cam()
    return t, world_from_vehicle @ vehicle_from_cam


def project(world_from_cam, points, noise_px, rng):
    """Observations (track_id, frame, x, y) of points in front of the camera and inside the image."""
    ids, frames, xs, ys = [], [], [], []
    cam_from_world = invert(world_from_cam)
    for k, T in enumerate(cam_from_world):
        pc = transform_points(T, points)
        front = pc[:, 2] > 1.0
        u = FX * pc[:, 0] / np.where(front, pc[:, 2], 1) + (WIDTH - 1) / 2
        v = FX * pc[:, 1] / np.where(front, pc[:, 2], 1) + (HEIGHT - 1) / 2
        seen = front & (u > 2) & (u < WIDTH - 3) & (v > 2) & (v < HEIGHT - 3) & (pc[:, 2] < 60)
        idx = np.flatnonzero(seen)
        ids.append(idx)
        frames.append(np.full(len(idx), k))
        xs.append(u[idx] + rng.normal(0, noise_px, len(idx)))
        ys.append(v[idx] + rng.normal(0, noise_px, len(idx)))
    return [np.concatenate(a) for a in (ids, frames, xs, ys)]


def make_sfm_run(root, frames=90, stop=None, moving_car=False, calibrated=True, seed=0) -> tuple[Run, np.ndarray]:
    """A run folder with the ingest and track artifacts of the synthetic street; returns the true poses."""
    rng = np.random.default_rng(seed)
    t, world_from_cam = camera_path(frames, stop=stop)
    points = street_points(rng)
    track_id, frame, x, y = project(world_from_cam, points, 0.3, rng)
    if moving_car:  # a car crossing 20 m ahead at 6 m/s: its tracks break the epipolar geometry
        car = np.column_stack([rng.uniform(18, 22, 300), rng.uniform(-10, -6, 300), rng.uniform(0.3, 1.5, 300)])
        c_ids, c_frames, cx, cy = [], [], [], []
        for k in range(frames):
            moved = car + [world_from_cam[0, 0, 3] + 12 * k / frames, 6.0 * k / 30, 0]
            i, f, u, v = project(world_from_cam[k : k + 1], moved, 0.3, rng)
            c_ids.append(i + len(points)), c_frames.append(f + k), cx.append(u), cy.append(v)
        track_id, frame = np.concatenate([track_id, *c_ids]), np.concatenate([frame, *c_frames])
        x, y = np.concatenate([x, *cx]), np.concatenate([y, *cy])
    run = Run(root)
    write_json(root / Run.SCENE, {"name": "synthetic"})
    guess = {"fx": FX} if calibrated else {"hfov_deg": float(np.degrees(2 * np.arctan(WIDTH / 2 / (1.15 * FX))))}
    camera = CameraSpec(width=WIDTH, height=HEIGHT, model="PINHOLE", cx=(WIDTH - 1) / 2, cy=(HEIGHT - 1) / 2, **guess)
    write_camera(run, camera_record(camera))
    write_frame_times(run, t)
    run.write_npz("track", "tracks.npz", track_id=track_id, frame=frame.astype(np.int32), x=x.astype(np.float32), y=y.astype(np.float32))
    return run, world_from_cam
