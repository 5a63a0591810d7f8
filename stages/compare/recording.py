"""``compare/recording.rrd``: one Rerun recording on one timeline (``video_time``, seconds) with
its blueprint built here: the dashcam frames with the simulated outlines beside the simulated
view, a 3D view and a map of GPS, fused and simulated tracks, and time series."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from stages.compare.inputs import Inputs, SimVehicle, sfm_points_in_world, tracking_error
from stages.simulate.body_mesh import car_mesh
from stages.simulate.deformation import deformed_vertices

TIMELINE = "video_time"
REAL, SIMULATED = "camera/real", "camera/simulated"
GPS_COLOUR, OUTLIER_COLOUR, FUSED_COLOUR = (70, 130, 255), (255, 40, 40), (40, 200, 90)
CONTACT_COLOUR, SFM_COLOUR = (255, 255, 255), (255, 255, 0)
IMPULSE_M_PER_NS = 1e-4
"""Impulse arrows: 1 m per 10 kN s."""
MESH_UPDATE_M = 1e-3
"""A body's mesh is logged anew when one of its bumper parts has moved this far since the last."""


def vehicle_colours(inputs: Inputs) -> dict[str, tuple[int, int, int]]:
    """One colour per vehicle, the same in every view and in the side-by-side video."""
    palette = ((255, 140, 0), (230, 60, 200), (0, 200, 220), (240, 220, 0), (150, 90, 255), (255, 90, 90))
    return {v.name: palette[i % len(palette)] for i, v in enumerate(inputs.vehicles)}


def blueprint(inputs: Inputs) -> rrb.Blueprint:
    """What the viewer opens on; only the views of what the run has."""
    scenes = [rrb.Spatial3DView(origin="world", name="3D (ENU, Z up)"), rrb.MapView(origin="map", name="map")]
    plots = [rrb.TimeSeriesView(origin=f"plots/{p}", name=name) for p, name in
             (("speed", "speed (m/s)"), ("steer", "steering (rad)"), ("torque", "drive torque (N·m)"), ("tracking_error", "tracking error (m)"))]  # fmt: skip
    rows = [rrb.Horizontal(*scenes), rrb.Horizontal(*plots)]
    if inputs.has_video:
        cameras = (rrb.Spatial2DView(origin=REAL, name="dashcam + simulated outlines"), rrb.Spatial2DView(origin=SIMULATED, name="simulated dashcam"))
        rows.insert(0, rrb.Horizontal(*cameras))
    return rrb.Blueprint(rrb.Vertical(*rows), rrb.TimePanel(state="collapsed"), collapse_panels=True)


def _yaw_quaternions_xyzw(yaw: np.ndarray) -> np.ndarray:
    """(T, 4) rotations about z by ``yaw``, as Rerun takes them (x, y, z, w)."""
    half = np.unwrap(yaw) / 2
    return np.column_stack([np.zeros((len(half), 2)), np.sin(half), np.cos(half)])


def _series(rec: rr.RecordingStream, entity: str, t_s: np.ndarray, values: np.ndarray, colour, name: str) -> None:
    keep = np.isfinite(values)
    if not keep.any():
        return
    rec.log(entity, rr.SeriesLines(colors=[colour], names=[name]), static=True)
    rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=t_s[keep])], columns=rr.Scalars.columns(scalars=values[keep]))


class Recording:
    """The recording being written to ``path`` (in the stage's staging folder)."""

    def __init__(self, path: Path, inputs: Inputs):
        self.rec = rr.RecordingStream("reenact", send_properties=False)
        self.rec.save(path, default_blueprint=blueprint(inputs))
        self.inputs = inputs
        self.colours = vehicle_colours(inputs)

    def log_static(self) -> None:
        """Everything that is not a video frame: tracks, animated boxes and the time series."""
        rec, inp = self.rec, self.inputs
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        gps = inp.gps
        outlier = np.isin(np.round(gps["t_s"], 6), np.round(inp.stats.get("fuse", {}).get("gps_outlier_t_s", []), 6))
        enu = np.column_stack([gps["e"], gps["n"], gps["u"]])
        for entity, rows, colour in (("gps/kept", ~outlier, GPS_COLOUR), ("gps/outliers", outlier, OUTLIER_COLOUR)):
            if rows.any():
                rec.log(f"world/{entity}", rr.Points3D(enu[rows], colors=colour, radii=0.4), static=True)
                rec.log(f"map/{entity}", rr.GeoPoints(lat_lon=np.column_stack([gps["lat"], gps["lon"]])[rows], colors=colour, radii=rr.Radius.ui_points(5)), static=True)
        fused_xyz = inp.fused.world_from_vehicle[:, :3, 3]
        self._track("fused", fused_xyz, FUSED_COLOUR)
        # the 1-sigma horizontal uncertainty as a band of discs along the path
        rec.log("world/fused/sigma", rr.Points3D(fused_xyz, radii=inp.fused.sigma_xy, colors=[(*FUSED_COLOUR, 50)]), static=True)
        self._sfm()
        _series(rec, "plots/speed/gps", gps["t_s"], gps["speed"], GPS_COLOUR, "GPS")
        _series(rec, "plots/speed/fused", inp.fused.t_s, inp.fused.speed, FUSED_COLOUR, "fused")
        for v in inp.vehicles:
            colour = self.colours[v.name]
            self._track(f"simulated/{v.name}", v.xyz, colour)
            half = np.array([v.preset.length_m, v.preset.width_m, v.preset.height_m]) / 2
            centre_x = v.box_corners()[:, 0].mean()
            poses = v.world_from_vehicle(v.t_s)
            centres = poses[:, :3, 3] + poses[:, :3, 0] * centre_x + poses[:, :3, 2] * half[2]
            quats = _yaw_quaternions_xyzw(v.yaw)
            rec.log(f"world/simulated/{v.name}/box", rr.Boxes3D(half_sizes=[half], colors=[colour], labels=[v.name]), static=True)
            rec.send_columns(f"world/simulated/{v.name}/box", indexes=[rr.TimeColumn(TIMELINE, duration=v.t_s)],
                             columns=rr.Boxes3D.columns(centers=centres, quaternions=quats))  # fmt: skip
            _series(rec, f"plots/speed/simulated_{v.name}", v.t_s, v.speed, colour, f"simulated {v.name}")
            _series(rec, f"plots/steer/{v.name}", v.t_s, v.steer, colour, v.name)
            _series(rec, f"plots/torque/{v.name}", v.t_s, v.torque, colour, v.name)
            _series(rec, f"plots/tracking_error/{v.name}", *tracking_error(v, inp.fused, inp.ego), colour, v.name)
            self._body(v)
        self._contacts()

    def _body(self, v: SimVehicle) -> None:
        """The vehicle's body mesh, moved with it and deformed by its bumper parts as they crush
        (the mesh in the vehicle frame under an animated transform)."""
        rec, colour = self.rec, self.colours[v.name]
        poses = v.world_from_vehicle(v.t_s)
        rec.send_columns(f"world/simulated/{v.name}/body", indexes=[rr.TimeColumn(TIMELINE, duration=v.t_s)],
                         columns=rr.Transform3D.columns(translation=poses[:, :3, 3], quaternion=_yaw_quaternions_xyzw(v.yaw)))  # fmt: skip
        mesh = car_mesh(v.preset)
        rec.log(f"world/simulated/{v.name}/body/mesh", rr.Mesh3D(vertex_positions=mesh.vertices, triangle_indices=mesh.faces,
                                                                 albedo_factor=[*colour, 160]), static=True)  # fmt: skip
        pose = np.hstack([v.bumper_crush_m, v.bumper_turn_rad])
        last = np.zeros(pose.shape[1])
        for i in np.flatnonzero(np.abs(pose).max(axis=1) >= MESH_UPDATE_M):
            if np.abs(pose[i] - last).max() >= MESH_UPDATE_M:
                rec.set_time(TIMELINE, duration=float(v.t_s[i]))
                vertices = deformed_vertices(mesh, v.preset, v.bumper_crush_m[i], v.bumper_turn_rad[i])
                rec.log(f"world/simulated/{v.name}/body/mesh", rr.Mesh3D.from_fields(vertex_positions=vertices))
                last = pose[i]

    def _contacts(self) -> None:
        """Each contact event at its first contact: the contact point, labelled with the bodies
        and delta-V, and the impulse on each vehicle as an arrow from it."""
        for i, event in enumerate(self.inputs.collisions):
            self.rec.set_time(TIMELINE, duration=float(event["t_first_contact_s"]))
            point = np.asarray(event["contact_point_enu_m"])
            shares = ", ".join(f"{name} {v['delta_v_kmh']:.0f} km/h @ {v['pdof_clock']} o'clock" for name, v in event["vehicles"].items())
            self.rec.log(f"world/contacts/{i}", rr.Points3D([point], radii=0.25, colors=CONTACT_COLOUR,
                                                            labels=[f"{' x '.join(event['bodies'])}: {shares}"]))  # fmt: skip
            names = list(event["vehicles"])
            if names:
                vectors = [IMPULSE_M_PER_NS * np.asarray(event["vehicles"][n]["impulse_ns"]) for n in names]
                self.rec.log(f"world/contacts/{i}/impulse", rr.Arrows3D(vectors=vectors, origins=[point] * len(names),
                                                                        colors=[self.colours.get(n, CONTACT_COLOUR) for n in names]))  # fmt: skip

    def _sfm(self) -> None:
        """The SfM points where the estimated cameras put them, the keyframes' camera path, and
        the dashcam's frustum moving along the estimated poses, one pose per video frame."""
        rec, inp = self.rec, self.inputs
        xyz, rgb = sfm_points_in_world(inp)
        if len(xyz):
            rec.log("world/sfm/points", rr.Points3D(xyz, colors=rgb, radii=0.08), static=True)
        if inp.keyframes is not None:
            for model in np.unique(inp.keyframes.model):
                t_s = np.sort(inp.keyframes.of_model(model).t_s)
                rec.log(f"world/sfm/cameras/{model}", rr.LineStrips3D([inp.world_from_cam(t_s)[:, :3, 3]], colors=SFM_COLOUR), static=True)
        if inp.has_video:
            c, poses = inp.camera, inp.world_from_cam(inp.frame_t_s)
            rec.log("world/camera", rr.Pinhole(image_from_camera=inp.matrix(), resolution=[c.width, c.height],
                                               camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=2.0), static=True)  # fmt: skip
            rec.send_columns("world/camera", indexes=[rr.TimeColumn(TIMELINE, duration=inp.frame_t_s)],
                             columns=rr.Transform3D.columns(translation=poses[:, :3, 3], mat3x3=poses[:, :3, :3]))  # fmt: skip

    def _track(self, name: str, xyz: np.ndarray, colour) -> None:
        self.rec.log(f"world/{name}/path", rr.LineStrips3D([xyz], colors=colour), static=True)
        lat, lon, _ = self.inputs.enu.to_geodetic(xyz[:, 0], xyz[:, 1], xyz[:, 2])
        self.rec.log(f"map/{name}", rr.GeoLineStrings(lat_lon=[np.column_stack([lat, lon])], colors=colour, radii=rr.Radius.ui_points(2)), static=True)

    def log_frame(self, t_s: float, real_jpeg: bytes, simulated_jpeg: bytes | None, outlines: dict[str, list[np.ndarray]]) -> None:
        """One video frame: both images and the outlines on the real one (empty ones clear the
        previous frame's)."""
        rec = self.rec
        rec.set_time(TIMELINE, duration=t_s)
        rec.log(f"{REAL}/image", rr.EncodedImage(contents=real_jpeg, media_type="image/jpeg"))
        strips = [s for name in outlines for s in outlines[name]]
        colours = [self.colours[name] for name in outlines for _ in outlines[name]]
        rec.log(f"{REAL}/image/outlines", rr.LineStrips2D(strips, colors=colours or None))
        if simulated_jpeg is not None:
            rec.log(f"{SIMULATED}/image", rr.EncodedImage(contents=simulated_jpeg, media_type="image/jpeg"))

    def close(self) -> None:
        """Flush every message and the footer: the file is complete when this returns."""
        self.rec.flush()
        self.rec.disconnect()
