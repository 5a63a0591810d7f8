"""The post-impact skid (DESIGN.md "Crashes"): from its release a braked vehicle slides on locked
wheels under isotropic Coulomb friction, F = -mu N v / max(|v|, creep) at each tyre's contact
against that point's sliding velocity, the friction of reconstruction practice (and of the
sample clips' truth, ``sample_videos/clipgen/crash.py``).

The friction is applied here as a force, not left to MuJoCo's tyre contacts: MuJoCo's contact
model is convex, and a contact that slides fast pushes its bodies apart. A sedan set sliding
sideways at 6.6 m/s on locked wheels hops on its tyres (wheels up to 8 mm off the ground, on
average 0.7 of its 4 tyres in contact), and its yaw decelerates at 23 deg/s^2 where Coulomb
friction on four tyres gives 52 (with the forces here 57; spinning in place 408 against 426).
The lift grows with the sliding speed (0.3 mm at 0.5 m/s, 1.2 at 2, 3.9 at 4); tyre damping,
impratio 1, pyramidal cones and noslip iterations left it as it was. A skidding vehicle's tyre
contacts carry the normal force alone (condim 1, with priority over the ground so that the
tyre's condim holds, and the solref and solimp MuJoCo mixed for them before), and the friction
(the coefficient MuJoCo mixed: the larger) acts on each wheel's upright at the contact point: the wheel is locked (the brakes hold
it), so its spin has no part in the slip.

Only ``after_contact: brake`` skids; a released vehicle rolling free (``roll``) keeps MuJoCo's
friction, hop included (stages/simulate/README.md, "Known limitations").
"""
from __future__ import annotations

import mujoco
import numpy as np

from stages.simulate.compiled import compiled

CREEP_M_S = 0.05
"""Below this sliding speed the friction falls off in proportion (the truth's regularisation): a
time constant of creep / (mu g) = 5 ms against the 2 ms step, so the explicit force settles a
stopped car without chatter."""


class Skid:
    """The skid's model settings and forces for a world's tyres on its ground: ``tyre_geoms``
    (n, 4) geom ids, ``vehicle_of_geom`` per geom id the vehicle whose tyre it is (else -1)."""

    def __init__(self, model: mujoco.MjModel, tyre_geoms: np.ndarray, vehicle_of_geom: np.ndarray, ground_geom: int):
        self.tyre_geoms = tyre_geoms
        self.uprights = model.body_parentid[model.geom_bodyid[tyre_geoms]]
        g, shape = ground_geom, tyre_geoms.shape
        self.rolling = {name: getattr(model, name)[tyre_geoms].copy() for name in ("geom_priority", "geom_condim", "geom_solref", "geom_solimp")}
        self.skidding = {
            "geom_priority": np.full(shape, model.geom_priority[g] + 1),
            "geom_condim": np.ones(shape, self.rolling["geom_condim"].dtype),
            # a contact of two geoms of one priority gets the mean of their solref and solimp (MuJoCo 4)
            **{name: (self.rolling[name] + getattr(model, name)[g]) / 2 for name in ("geom_solref", "geom_solimp")},
        }
        self.friction = np.maximum(model.geom_friction[tyre_geoms[:, 0], 0], model.geom_friction[g, 0])
        """Per vehicle, the sliding friction its tyres had on the ground (MuJoCo takes the larger)."""
        self.upright_of_geom = np.full(model.ngeom, -1)
        self.upright_of_geom[tyre_geoms] = self.uprights
        self.vehicle_of_geom = vehicle_of_geom
        self.on = np.zeros(len(tyre_geoms), bool)
        """Per vehicle, whether the model is set for it to skid."""

    def set(self, model: mujoco.MjModel, data: mujoco.MjData, skidding: np.ndarray) -> None:
        """Set each vehicle's tyre contacts in the model for ``skidding`` or rolling (a model
        parameter, like the brakes: every rollout sets it from its state); a vehicle that stops
        skidding loses its skid forces."""
        for v in np.flatnonzero(skidding != self.on):
            for name, values in (self.skidding if skidding[v] else self.rolling).items():
                getattr(model, name)[self.tyre_geoms[v]] = values[v]
            if not skidding[v]:
                data.xfrc_applied[self.uprights[v]] = 0.0
            self.on[v] = skidding[v]

    def follow(self, model: mujoco.MjModel, data: mujoco.MjData, skidding: np.ndarray) -> None:
        """After a physics step: the model set for ``skidding`` and the skid forces of the next
        step from this one's contacts and velocities."""
        self.set(model, data, skidding)
        if not self.on.any():
            return
        contact = data.contact
        skid_wrenches(
            data.xfrc_applied, contact.geom, contact.pos, contact.frame, contact.efc_address, data.efc_force,
            self.vehicle_of_geom, self.upright_of_geom, self.on, self.friction, self.uprights, data.cvel,
            data.subtree_com, model.body_rootid, data.xipos,
        )  # fmt: skip


@compiled
def skid_wrenches(xfrc, contact_geom, contact_pos, contact_frame, contact_efc, efc_force, vehicle_of_geom,
                  upright_of_geom, skidding, friction, uprights, cvel, subtree_com, body_rootid, xipos):  # fmt: skip
    """:meth:`Skid.follow`'s forces into ``xfrc`` (MuJoCo's ``xfrc_applied``: force, then torque
    about the body's centre of mass) on the uprights of the ``skidding`` vehicles."""
    for v in range(len(skidding)):
        if skidding[v]:
            for b in uprights[v]:
                xfrc[b, :] = 0.0
    for c in range(len(contact_geom)):
        tyre = contact_geom[c, 1] if vehicle_of_geom[contact_geom[c, 1]] >= 0 else contact_geom[c, 0]
        v = vehicle_of_geom[tyre]
        if v < 0 or not skidding[v] or contact_efc[c] < 0:
            continue
        normal_n = efc_force[contact_efc[c]]
        if normal_n <= 0.0:
            continue
        b = upright_of_geom[tyre]
        n = contact_frame[c, :3]  # the contact normal (either way: only the plane across it counts)
        velocity = cvel[b, 3:] + np.cross(cvel[b, :3], contact_pos[c] - subtree_com[body_rootid[b]])
        sliding = velocity - (velocity[0] * n[0] + velocity[1] * n[1] + velocity[2] * n[2]) * n
        force = -friction[v] * normal_n / max(np.sqrt(sliding @ sliding), CREEP_M_S) * sliding
        xfrc[b, :3] += force
        xfrc[b, 3:] += np.cross(contact_pos[c] - xipos[b], force)
