"""The factor graph: vehicle poses (world_from_vehicle, Pose3) at every video frame and GPS epoch,
solved by batch Levenberg-Marquardt, with marginal covariances.

Factors (all GTSAM built-ins; a CustomFactor is ~60x slower):
- SfM: BetweenFactorPose3 between consecutive keyframes, the metric relative vehicle motion.
- Motion prior between consecutive nodes: BetweenFactorPose3 whose forward step is GPS Doppler
  speed x dt. Where an SfM model covers the step, its rotation and lateral/vertical motion are
  the SfM motion interpolated between keyframes (interpolate.py; a sliding car may slide), and a
  forward-only factor from GPS speed sits beside SfM's forward step; in gaps
  they are zero: non-holonomic and planar (the rear-axle reference point moves along its
  heading, no vertical motion, roll/pitch steady), yaw loose. In a standstill span a
  zero-motion factor replaces it.
- GPS: GPSFactorArm (antenna lever arm) with Huber noise, sigma = UERE x HDOP.
- Attitude: a weak PriorFactorPose3 on roll/pitch (gravity gauge) at every node, which also
  carries the heading from the GPS Doppler course at fixes that have one (bias-free, unlike
  headings from positions); position free.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from stages import geometry

LOOSE = 1e3
"""Sigma of a component a factor leaves free (m or rad)."""
STILL_SIGMA = (1e-4, 1e-3)
"""Zero-motion factor sigmas: rotation (rad) and translation (m) per step."""


@dataclass(frozen=True)
class MotionPrior:
    """Random-walk densities (per sqrt(second)) of the motion prior between consecutive nodes."""

    lateral_m: float
    vertical_m: float
    tilt_rad: float
    yaw_rad: float
    abs_tilt_rad: float


@dataclass
class Problem:
    """Everything the graph is built from; arrays indexed by node or by GPS fix."""

    node_t_s: np.ndarray
    init: np.ndarray
    """(n, 4, 4) initial world_from_vehicle."""
    step: np.ndarray
    """(n-1, 4, 4) motion prior per consecutive node pair (forward translation from GPS speed)."""
    step_rot_sigma_rad: np.ndarray
    """(n-1, 3) roll, pitch, yaw sigmas of the motion prior."""
    forward_sigma_m: np.ndarray
    still_step: np.ndarray
    """(n-1,) True where both nodes lie in a standstill span."""
    yaw_prior_rad: np.ndarray
    """(n,) heading measurement per node (NaN: none) and its sigma."""
    yaw_sigma_rad: np.ndarray
    gps_node: np.ndarray
    gps_enu_m: np.ndarray
    gps_hdop: np.ndarray
    antenna_m: np.ndarray
    prior: MotionPrior
    sfm_steps: list[tuple[int, int, np.ndarray, float, float]] = field(default_factory=list)
    """(node a, node b, relative vehicle pose a->b, rotation sigma rad, translation sigma m)."""
    speed_step_m: np.ndarray | None = None
    """(n-1,) forward step from GPS speed where ``step`` carries SfM's translation (NaN elsewhere:
    there ``step`` carries it), and its sigma."""
    speed_step_sigma_m: np.ndarray | None = None


def key(i: int) -> int:
    return gtsam.symbol("x", int(i))


def motion_factors(p: Problem) -> list:
    dt = np.diff(p.node_t_s)
    root = np.sqrt(dt)
    out = []
    still_noise = gtsam.noiseModel.Diagonal.Sigmas(np.repeat(STILL_SIGMA, 3))
    for i in range(len(dt)):
        if p.still_step[i]:
            out.append(gtsam.BetweenFactorPose3(key(i), key(i + 1), gtsam.Pose3(), still_noise))
            continue
        sigmas = np.concatenate([
            p.step_rot_sigma_rad[i], [p.forward_sigma_m[i], p.prior.lateral_m * root[i], p.prior.vertical_m * root[i]]
        ])  # fmt: skip
        out.append(gtsam.BetweenFactorPose3(key(i), key(i + 1), gtsam.Pose3(p.step[i]), gtsam.noiseModel.Diagonal.Sigmas(sigmas)))
    return out


def speed_factors(p: Problem) -> list:
    """Forward-only steps from GPS speed beside SfM's interpolated translation: between keyframes
    the spline follows their position noise (0.7% of a step on curvy_road, 0.16 m/s), which the
    speed, interpolated between fixes at its own noise, averages down."""
    if p.speed_step_m is None:
        return []
    out = []
    for i in np.flatnonzero(np.isfinite(p.speed_step_m) & ~p.still_step):
        sigmas = np.array([LOOSE] * 3 + [p.speed_step_sigma_m[i], LOOSE, LOOSE])
        step = gtsam.Pose3(gtsam.Rot3(), np.array([p.speed_step_m[i], 0.0, 0.0]))
        out.append(gtsam.BetweenFactorPose3(key(i), key(i + 1), step, gtsam.noiseModel.Diagonal.Sigmas(sigmas)))
    return out


def attitude_factors(p: Problem, huber_k: float) -> list:
    """Roll and pitch near zero (road roughly level); yaw from the course where there is one."""
    has_yaw = np.isfinite(p.yaw_prior_rad)
    yaw = np.where(has_yaw, p.yaw_prior_rad, geometry.yaw_pitch_roll(p.init[:, :3, :3])[:, 0])
    yaw_sigma = np.where(has_yaw, p.yaw_sigma_rad, LOOSE)
    huber = gtsam.noiseModel.mEstimator.Huber.Create(huber_k)
    out = []
    for i in range(len(p.node_t_s)):
        base = gtsam.noiseModel.Diagonal.Sigmas(np.array([p.prior.abs_tilt_rad] * 2 + [yaw_sigma[i]] + [LOOSE] * 3))
        noise = gtsam.noiseModel.Robust.Create(huber, base) if has_yaw[i] else base
        out.append(gtsam.PriorFactorPose3(key(i), gtsam.Pose3(gtsam.Rot3.Rz(yaw[i]), p.init[i, :3, 3]), noise))
    return out


def gps_factors(p: Problem, use: np.ndarray, uere_m: tuple[float, float], huber_k: float) -> list:
    out = []
    for j in np.flatnonzero(use):
        sigma_h, sigma_v = uere_m[0] * p.gps_hdop[j], uere_m[1] * p.gps_hdop[j]
        base = gtsam.noiseModel.Diagonal.Sigmas(np.array([sigma_h, sigma_h, sigma_v]))
        noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(huber_k), base)
        out.append(gtsam.GPSFactorArm(key(p.gps_node[j]), p.gps_enu_m[j], p.antenna_m, noise))
    return out


def sfm_factors(p: Problem) -> list:
    return [
        gtsam.BetweenFactorPose3(
            key(a), key(b), gtsam.Pose3(rel), gtsam.noiseModel.Diagonal.Sigmas(np.array([s_rot] * 3 + [s_t] * 3))
        )
        for a, b, rel, s_rot, s_t in p.sfm_steps
    ]


def build(p: Problem, use_gps: np.ndarray, uere_m: tuple[float, float], huber_k: float) -> gtsam.NonlinearFactorGraph:
    graph = gtsam.NonlinearFactorGraph()
    for factor in motion_factors(p) + speed_factors(p) + attitude_factors(p, huber_k) + gps_factors(p, use_gps, uere_m, huber_k) + sfm_factors(p):
        graph.add(factor)
    return graph


def initial_values(poses: np.ndarray) -> gtsam.Values:
    values = gtsam.Values()
    for i, pose in enumerate(poses):
        values.insert(key(i), gtsam.Pose3(pose))
    return values


def optimise(graph: gtsam.NonlinearFactorGraph, init: gtsam.Values) -> tuple[gtsam.Values, int]:
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    params.setRelativeErrorTol(1e-6)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, init, params)
    result = optimizer.optimize()
    return result, int(optimizer.iterations())


def poses_of(values: gtsam.Values, n: int) -> np.ndarray:
    return np.array([values.atPose3(key(i)).matrix() for i in range(n)])


def gps_residuals(p: Problem, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal and vertical antenna residuals (m) at every fix."""
    predicted = geometry.transform_points(poses[p.gps_node], p.antenna_m)
    d = p.gps_enu_m - predicted
    return np.linalg.norm(d[:, :2], axis=1), np.abs(d[:, 2])


def estimate_uere(res_h: np.ndarray, res_v: np.ndarray, hdop: np.ndarray, floor_m: float) -> tuple[float, float]:
    """Per-axis UERE from HDOP-normalised residuals, robustly (median of a Rayleigh / half-normal).

    For a 2-D normal with per-axis sigma, median(r^2) = 2 ln 2 sigma^2; for |z|, median = 0.674 sigma.
    """
    u_h = np.sqrt(np.median((res_h / hdop) ** 2) / (2 * np.log(2)))
    # robust.mad_sigma's estimator but for its constant (1 / 0.6745 = 1.48258, not 1.4826): kept, so the output stays
    u_v = np.median(res_v / hdop) / 0.6745
    return max(float(u_h), floor_m), max(float(u_v), floor_m)


@dataclass(frozen=True)
class Solution:
    poses: np.ndarray
    gps_inlier: np.ndarray
    uere_m: tuple[float, float]
    res_h_m: np.ndarray
    res_v_m: np.ndarray
    iterations: int
    rounds: int
    graph: gtsam.NonlinearFactorGraph
    values: gtsam.Values


def solve(p: Problem, uere_m: tuple[float, float], huber_k: float, gate_sigma: float, max_rounds: int) -> Solution:
    """LM, then reject fixes beyond ``gate_sigma`` (normalised horizontal residual) and re-estimate
    the UERE from the inliers; repeat until the inlier set is stable."""
    use = np.ones(len(p.gps_node), bool)
    values, iterations = initial_values(p.init), 0
    for rounds in range(1, max_rounds + 1):
        graph = build(p, use, uere_m, huber_k)
        values, its = optimise(graph, values)
        iterations += its
        res_h, res_v = gps_residuals(p, poses_of(values, len(p.node_t_s)))
        uere_m = estimate_uere(res_h[use], res_v[use], p.gps_hdop[use], floor_m=0.05)
        new_use = res_h / (uere_m[0] * p.gps_hdop) < gate_sigma
        if np.array_equal(new_use, use):
            break
        use = new_use
    return Solution(poses_of(values, len(p.node_t_s)), use, uere_m, res_h, res_v, iterations, rounds, graph, values)


def sigma_xy(solution: Solution, nodes: np.ndarray) -> np.ndarray:
    """1-sigma horizontal uncertainty (m): sqrt of the larger eigenvalue of the marginal xy covariance.

    GTSAM's Pose3 covariance is in the body frame [rot, trans]; rotate the translation block to world.
    """
    marginals = gtsam.Marginals(solution.graph, solution.values)
    out = np.empty(len(nodes))
    for n, i in enumerate(nodes):
        rot = solution.poses[i, :3, :3]
        cov = rot @ marginals.marginalCovariance(key(i))[3:, 3:] @ rot.T
        out[n] = np.sqrt(np.linalg.eigvalsh(cov[:2, :2])[-1])
    return out
