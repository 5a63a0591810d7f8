"""Procedural textures (numpy RGB images) for the rendered world, deterministic from a seed.

Every surface carries fine-grained, non-repeating detail so that KLT and SIFT find features, and
large surfaces vary at several scales so that one tile does not look like the next.
"""
from __future__ import annotations

import cv2
import numpy as np


def _noise(rng: np.random.Generator, size: tuple[int, int], blur_px: float) -> np.ndarray:
    """Zero-mean, unit-variance noise low-passed at ``blur_px`` (wraps, so tiles join seamlessly)."""
    field = rng.standard_normal(size)
    if blur_px > 0:  # Gaussian blur in the frequency domain is periodic, so tiles join seamlessly
        fy, fx = np.fft.fftfreq(size[0])[:, None], np.fft.fftfreq(size[1])[None, :]
        field = np.fft.ifft2(np.fft.fft2(field) * np.exp(-2 * (np.pi * blur_px) ** 2 * (fx**2 + fy**2))).real
    return ((field - field.mean()) / (field.std() + 1e-9)).astype(np.float32)


def _rgb(grey: np.ndarray, tint: tuple[float, float, float]) -> np.ndarray:
    return np.clip(grey[..., None] * np.array(tint, np.float32), 0, 255).astype(np.uint8)


def asphalt(rng: np.random.Generator, size_px: int = 1024) -> np.ndarray:
    """Asphalt: grain at pixel scale, aggregate blotches, wear streaks and dark patches."""
    shape = (size_px, size_px)
    grey = 92 + 16 * _noise(rng, shape, 0) + 7 * _noise(rng, shape, 2) + 9 * _noise(rng, shape, 40)
    pebbles = rng.random(shape) < 0.01
    grey[pebbles] += rng.uniform(25, 60, pebbles.sum())
    for _ in range(6):
        x0, y0 = rng.integers(0, size_px, 2)
        w, h = rng.integers(40, 220, 2)
        patch = np.zeros(shape, np.float32)
        patch[y0 : y0 + h, x0 : x0 + w] = 1
        grey -= 14 * cv2.GaussianBlur(patch, (0, 0), 3)
    for _ in range(8):
        points = np.cumsum(rng.normal(0, 18, (12, 2)), 0) + rng.integers(0, size_px, 2)
        crack = np.zeros(shape, np.uint8)
        cv2.polylines(crack, [points.astype(np.int32)], False, 1, 2)
        grey[crack > 0] -= 35
    return _rgb(grey, (1.0, 1.0, 1.02))


def paving(rng: np.random.Generator, size_px: int = 512, tiles: int = 8) -> np.ndarray:
    """Concrete sidewalk slabs: per-slab shade, grain, dark joints."""
    tile_px = size_px // tiles
    shade = np.kron(rng.normal(0, 9, (tiles, tiles)), np.ones((tile_px, tile_px)))
    grey = 158 + shade + 10 * _noise(rng, (size_px, size_px), 0) + 6 * _noise(rng, (size_px, size_px), 20)
    grey[::tile_px, :] -= 50
    grey[:, ::tile_px] -= 50
    return _rgb(grey, (1.0, 0.99, 0.96))


def stone(rng: np.random.Generator, size_px: int = 256) -> np.ndarray:
    """Granite kerb stone."""
    grey = 170 + 22 * _noise(rng, (size_px, size_px), 0) + 8 * _noise(rng, (size_px, size_px), 6)
    return _rgb(grey, (1.0, 1.0, 1.0))


def grass(rng: np.random.Generator, size_px: int = 512) -> np.ndarray:
    """Meadow grass: blades at pixel scale, patches of dry and lush green."""
    shape = (size_px, size_px)
    bright = 1.0 + 0.25 * _noise(rng, shape, 0) + 0.12 * _noise(rng, shape, 3)
    dry = np.clip(0.5 + 0.35 * _noise(rng, shape, 30), 0, 1)
    r = (55 + 60 * dry) * bright
    g = (95 + 35 * dry) * bright
    b = (35 + 20 * dry) * bright
    return np.clip(np.stack([r, g, b], -1), 0, 255).astype(np.uint8)


def foliage(rng: np.random.Generator, size_px: int = 256) -> np.ndarray:
    """Leaves of a tree crown: dark and lit clumps."""
    shape = (size_px, size_px)
    light = np.clip(0.55 + 0.3 * _noise(rng, shape, 4) + 0.2 * _noise(rng, shape, 0), 0.1, 1.2)
    return np.clip(np.stack([70 * light, 120 * light, 45 * light], -1), 0, 255).astype(np.uint8)


FACADE_COLOURS = np.array(
    [[214, 196, 160], [190, 120, 90], [225, 215, 190], [160, 165, 170], [200, 170, 120], [150, 80, 60],
     [180, 195, 205], [230, 225, 215], [120, 110, 100], [205, 185, 150], [170, 140, 110], [215, 160, 120]],
    np.float32,
)


def facade(rng: np.random.Generator, width_m: float, height_m: float, px_per_m: float = 16.0) -> np.ndarray:
    """A building front: plaster or brick of a random colour, storeys of windows with varied
    glass (dark, reflecting sky, lit, curtained), and a ground floor with shop windows and a door.

    Row 0 of the image is the top of the building.
    """
    w, h = max(32, int(width_m * px_per_m)), max(32, int(height_m * px_per_m))
    base = FACADE_COLOURS[rng.integers(len(FACADE_COLOURS))] * rng.uniform(0.85, 1.1)
    wall = base * (1 + 0.06 * _noise(rng, (h, w), 0)[..., None] + 0.05 * _noise(rng, (h, w), 8)[..., None])
    storey_m = rng.uniform(2.9, 3.6)
    bay_m = rng.uniform(2.2, 3.8)
    win_w_m, win_h_m = bay_m * rng.uniform(0.4, 0.65), storey_m * rng.uniform(0.4, 0.6)
    frame = np.array([235, 235, 230] if rng.random() < 0.6 else [60, 55, 50], np.float32)
    n_bays = max(1, int(width_m / bay_m))
    margin_m = (width_m - n_bays * bay_m) / 2
    ground_m = storey_m * 1.2
    for storey in range(int((height_m - ground_m) / storey_m)):
        top_m = height_m - ground_m - (storey + 1) * storey_m + (storey_m - win_h_m) * 0.6
        for bay in range(n_bays):
            left_m = margin_m + bay * bay_m + (bay_m - win_w_m) / 2
            _window(rng, wall, left_m, top_m, win_w_m, win_h_m, px_per_m, frame)
    _ground_floor(rng, wall, width_m, height_m, ground_m, px_per_m)
    return np.clip(wall, 0, 255).astype(np.uint8)


def _window(rng, img, left_m, top_m, w_m, h_m, px_per_m, frame) -> None:
    x0, y0 = int(left_m * px_per_m), int(top_m * px_per_m)
    x1, y1 = x0 + max(3, int(w_m * px_per_m)), y0 + max(3, int(h_m * px_per_m))
    kind = rng.random()
    if kind < 0.15:
        glass = np.array([235, 215, 150]) * rng.uniform(0.8, 1.0)  # lit room
    elif kind < 0.35:
        glass = np.array([200, 195, 185]) * rng.uniform(0.7, 1.0)  # curtains
    else:
        glass = np.array([60, 75, 95]) * rng.uniform(0.6, 1.6)  # dark or sky-reflecting glass
    img[y0 - 1 : y1 + 1, x0 - 1 : x1 + 1] = frame
    pane = glass + 12 * rng.standard_normal((y1 - y0, x1 - x0, 1))
    pane += np.linspace(18, -18, y1 - y0)[:, None, None]  # sky reflection brighter at the top
    img[y0:y1, x0:x1] = pane
    img[y0:y1, (x0 + x1) // 2] = frame  # mullion


def _ground_floor(rng, img, width_m, height_m, ground_m, px_per_m) -> None:
    top = int((height_m - ground_m) * px_per_m)
    img[top : top + 3] *= 0.6  # cornice shadow line
    x = rng.uniform(0.3, 1.2)
    while x < width_m - 1.5:
        w_m = rng.uniform(1.0, 4.0)
        if x + w_m > width_m - 0.3:
            break
        door = rng.random() < 0.3
        h_m = ground_m * (0.78 if door else rng.uniform(0.5, 0.7))
        x0, x1 = int(x * px_per_m), int((x + min(w_m, 1.2 if door else w_m)) * px_per_m)
        y1 = int(height_m * px_per_m) - (0 if door else int(0.5 * px_per_m))
        y0 = y1 - int(h_m * px_per_m)
        colour = np.array([70, 50, 35]) if door else np.array([45, 60, 70]) * rng.uniform(0.8, 2.2)
        img[y0:y1, x0:x1] = colour + 10 * rng.standard_normal((y1 - y0, x1 - x0, 1))
        x += w_m + rng.uniform(0.4, 2.0)


def car_paint(rng: np.random.Generator) -> tuple[float, float, float]:
    """A common car colour (white, silver, black, grey, blue, red ...) as RGB in [0, 1]."""
    palette = np.array(
        [[0.92, 0.92, 0.9], [0.7, 0.71, 0.73], [0.08, 0.08, 0.09], [0.35, 0.36, 0.38], [0.1, 0.2, 0.5],
         [0.6, 0.05, 0.05], [0.15, 0.3, 0.2], [0.55, 0.45, 0.3], [0.8, 0.75, 0.6], [0.2, 0.35, 0.6]]
    )
    return tuple(float(c) for c in palette[rng.integers(len(palette))] * rng.uniform(0.9, 1.05))
