"""Each SfM model made metric and put on the GPS frame (the per-model half of fuse, before the graph).

Per model: road-plane local scale (road_plane.py, or a rough Doppler scale where the road is not
seen) -> 4-DoF Sim3 to the GPS fixes (sim3.py), direction of travel checked -> heading drift
against the GPS course removed (drift.py) -> apparent-slip noise removed (slip.py) -> Doppler
correction of the local scale (doppler.py) -> Sim3 again. Models that disagree with GPS, or whose
path and heading disagree like no rolling car's, are dropped with a warning.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from stages import geometry, robust
from stages.fuse import doppler, drift, road_plane, sim3, slip, standstill
from stages.fuse.config import FuseConfig, ModelStats
from stages.fuse.inputs import FuseInputs, Gps, Rig, SfmModel


@dataclass(frozen=True)
class MetricModel:
    """A model with metric (road-plane scaled) poses, its local scale and its GPS alignment."""

    model: SfmModel
    local: road_plane.LocalScale | None
    alignment: sim3.Alignment
    heading_drift_rad_s: float
    """Heading drift rate removed from the model before the final alignment (0: none significant)."""
    course_sigma_rad: float | None
    """GPS course noise measured against the model's heading (None: too few moving fixes)."""
    doppler_scale: np.ndarray
    """Per-keyframe scale correction from GPS Doppler speed applied on top of the road plane's."""
    apparent_slip: slip.Slip | None
    """Apparent slip of the keyframe steps before its noise was removed (None: too few moving steps)."""

    @property
    def scale_drift(self) -> float:
        """Spread of the local scale applied along the model (road plane x Doppler)."""
        return road_plane.relative_spread(self.doppler_scale * (self.local.scale if self.local is not None else 1.0))

    def step_rel_sigma(self, gps: Gps, fallback: float) -> np.ndarray:
        """Relative sigma of each keyframe step's length: the larger of the road-plane scatter and
        the scatter against Doppler speed (the fallback without either)."""
        rel = np.full(len(self.model.t_s) - 1, fallback)
        if self.local is not None:
            rel = np.maximum(self.local.rel_sigma[1:], self.local.rel_sigma[:-1])
        scatter = doppler.speed_scale_scatter(self.alignment.world_from_cam, self.model.t_s, gps, standstill.DRIVING_M_S)
        return rel if scatter is None else np.maximum(rel, scatter) if self.local is not None else np.full_like(rel, scatter)


def road_view(cfg: FuseConfig) -> road_plane.RoadView:
    """Which model points count as road (road_plane.road_height), from the settings."""
    return road_plane.RoadView(*cfg.road_depression_deg, cfg.road_lateral_ratio, cfg.road_min_points, cfg.road_max_tilt_deg)


def metric_poses(model: SfmModel, gps: Gps, rig: Rig, cfg: FuseConfig, warnings: list[str]) -> tuple[np.ndarray, road_plane.LocalScale | None]:
    """Keyframe poses in metres: road-plane local scale where the road is seen, else a rough
    GPS speed ratio (the Sim3 refines the average either way). A road-plane scale that wanders
    more than monocular SfM drifts is taken as planes fitted to other surfaces, and not used."""
    local = road_plane.local_scale(model, rig, road_view(cfg), cfg.scale_window_s, cfg.sfm_scale_sigma) if len(model.points) else None
    if local is not None and local.drift > cfg.max_road_scale_spread:
        warnings.append(
            f"SfM model {model.model_id}: the road-plane scale spreads {100 * local.drift:.0f}% "
            f"(> {100 * cfg.max_road_scale_spread:.0f}%); GPS speed scales it instead"
        )
        local = None
    step = local.scale if local is not None else np.full(len(model.t_s), doppler.rough_scale(model, gps))
    return rescale(model, step), local


def rescale(model: SfmModel, step_scale: np.ndarray) -> np.ndarray:
    """World-from-camera poses with each keyframe step's translation multiplied by its scale.

    c'_0 = s_0 c_0, c'_k+1 = c'_k + s_(k+1/2) (c_k+1 - c_k): the local scale is applied to the
    motion, so drift is undone along the track (a single global scale cannot do that).
    """
    centres = model.world_from_cam[:, :3, 3]
    mid = 0.5 * (step_scale[1:] + step_scale[:-1])
    steps = np.diff(centres, axis=0) * mid[:, None]
    out = model.world_from_cam.copy()
    out[:, :3, 3] = step_scale[0] * centres[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
    return out


def prepare_models(inputs: FuseInputs, cfg: FuseConfig, warnings: list[str]):
    """Metric poses (road-plane or rough scale) of each model that spans some time."""
    metric = []
    for model in inputs.models:
        if model.duration_s <= 0:
            continue
        poses, local = metric_poses(model, inputs.gps, inputs.rig, cfg, warnings)
        metric.append((model, poses, local))
    return metric


def without_heading_drift(alignment: sim3.Alignment, gps: Gps, rig: Rig, cfg: FuseConfig, model_id: int, warnings):
    """The aligned keyframe poses with a significant heading drift removed (drift.py), its rate,
    and the course noise about the drift line (None when too few fixes move)."""
    world_from_vehicle = alignment.world_from_cam @ geometry.invert(rig.vehicle_from_cam)
    found = drift.heading_drift(alignment.t_key_s, world_from_vehicle, gps, rig.antenna_m, standstill.DRIVING_M_S, cfg.huber_k)
    if found is None:
        return alignment.world_from_cam, 0.0, None
    if not found.significant:
        return alignment.world_from_cam, 0.0, found.course_sigma_rad
    warnings.append(
        f"SfM model {model_id}: heading drifts {np.degrees(found.rate_rad_s):+.2f} deg/s "
        f"(+- {np.degrees(found.sigma_rad_s):.2f}) against the GPS course; removed"
    )
    removed = drift.remove_drift(alignment.t_key_s, world_from_vehicle, found.rate_rad_s) @ rig.vehicle_from_cam
    return removed, found.rate_rad_s, found.course_sigma_rad


def without_slip_noise(t_key_s: np.ndarray, world_from_cam: np.ndarray, rig: Rig) -> tuple[np.ndarray, slip.Slip | None]:
    """Metric keyframe poses with the noise of their apparent slip removed (slip.py), and the slip."""
    cam_from_vehicle = geometry.invert(rig.vehicle_from_cam)
    found = slip.apparent_slip(t_key_s, world_from_cam @ cam_from_vehicle, standstill.DRIVING_M_S)
    if found is None:
        return world_from_cam, None
    return slip.without_slip_noise(world_from_cam @ cam_from_vehicle, found) @ rig.vehicle_from_cam, found


def align_models(metric, gps: Gps, rig: Rig, cfg: FuseConfig, sigma_h0: np.ndarray, path, warnings) -> list[MetricModel]:
    """Per model: Sim3 to GPS, direction checked, heading drift and slip noise removed, Doppler
    local-scale correction, Sim3 again; models that disagree with GPS or with a rolling car dropped."""
    out = []
    for model, poses, local in metric:
        try:
            alignment = sim3.align_to_gps(poses, model.t_s, gps, sigma_h0, rig, cfg.huber_k, cfg.outlier_gate_sigma)
        except ValueError:
            warnings.append(f"SfM model {model.model_id} overlaps fewer than three GPS fixes; not used")
            continue
        sim3.check_direction(alignment, gps, sigma_h0, rig, path)
        world_from_cam, drift_rad_s, course_sigma_rad = without_heading_drift(alignment, gps, rig, cfg, model.model_id, warnings)
        world_from_cam, found_slip = without_slip_noise(model.t_s, world_from_cam, rig)
        if found_slip is not None and found_slip.sigma_rad > np.radians(cfg.max_slip_scatter_deg):
            warnings.append(
                f"SfM model {model.model_id}: its path and heading disagree by a varying "
                f"{np.degrees(found_slip.sigma_rad):.1f} deg (> {cfg.max_slip_scatter_deg} deg): not a rolling car; not used"
            )
            continue
        correction = doppler.doppler_correction(
            world_from_cam, model.t_s, gps, standstill.DRIVING_M_S, robust.white_noise_sigma(gps.speed_m_s)
        )
        corrected = rescale(replace(model, world_from_cam=world_from_cam), correction)
        doppler_scaled = bool(np.any(correction != 1.0))
        alignment = sim3.align_to_gps(
            corrected, model.t_s, gps, sigma_h0, rig, cfg.huber_k, cfg.outlier_gate_sigma, with_scale=not doppler_scaled
        )
        rms_m = float(np.sqrt(np.mean(alignment.residual_m[alignment.inlier] ** 2)))
        inlier_fraction = float(alignment.inlier.mean())
        if inlier_fraction < 0.5 or rms_m > cfg.sim3_max_rms_sigma * float(np.median(sigma_h0[alignment.gps_used])):
            warnings.append(
                f"SfM model {model.model_id} disagrees with GPS (Sim3 RMS {rms_m:.1f} m, {100 * inlier_fraction:.0f}% "
                "of fixes inliers): a degenerate reconstruction; not used"
            )
            continue
        out.append(MetricModel(model, local, alignment, drift_rad_s, course_sigma_rad, correction, found_slip))
    return out


def model_stats(m: MetricModel) -> ModelStats:
    raw = np.linalg.norm(np.diff(m.model.world_from_cam[:, :3, 3], axis=0), axis=1)
    metric = np.linalg.norm(np.diff(m.alignment.world_from_cam[:, :3, 3], axis=0), axis=1)
    moving = raw > 1e-9
    a = m.alignment
    return ModelStats(
        model_id=m.model.model_id,
        keyframes=len(m.model.t_s),
        t_start_s=float(m.model.t_s[0]),
        t_end_s=float(m.model.t_s[-1]),
        road_plane_keyframes=int(m.local.measured.sum()) if m.local is not None else 0,
        metres_per_unit=float(np.median(metric[moving] / raw[moving])) if moving.any() else float("nan"),
        scale_drift=m.scale_drift,
        gps_scale_correction=a.scale,
        sim3_rms_m=float(np.sqrt(np.mean(a.residual_m[a.inlier] ** 2))),
        heading_drift_deg_s=float(np.degrees(m.heading_drift_rad_s)),
        slip_sigma_deg=float(np.degrees(m.apparent_slip.sigma_rad)) if m.apparent_slip is not None else None,
        slide_steps=int(m.apparent_slip.slide.sum()) if m.apparent_slip is not None else 0,
    )
