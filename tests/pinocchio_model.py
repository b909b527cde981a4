"""An equivalent Pinocchio model of a linmodel.Robot: the independent reference for the tests.

The vehicle is three joints (PX, PY, RZ) carrying the vehicle body at the last; each link is an
RZ joint at the end of the previous link (joint 1 at ``vehicle.mount``), its inertia at
``com * length`` on the link's x axis; the payload a point mass at the last link's tip.
Pinocchio's configuration then equals ours: q = [x_v, y_v, theta_v, theta_1..theta_n].
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

import linmodel


def _inertia(mass: float, com_x: float, izz: float) -> pin.Inertia:
    # Planar motion only exercises I_zz; give I_xx, I_yy a valid positive value.
    I = np.diag([max(izz, 1e-6), max(izz, 1e-6), izz])
    return pin.Inertia(mass, np.array([com_x, 0.0, 0.0]), I)


def build(robot: linmodel.Robot) -> tuple[pin.Model, pin.Data]:
    model = pin.Model()
    model.gravity.linear = np.array([0.0, -robot.world.gravity, 0.0])
    eye = pin.SE3.Identity()
    jx = model.addJoint(0, pin.JointModelPX(), eye, "x_v")
    jy = model.addJoint(jx, pin.JointModelPY(), eye, "y_v")
    jt = model.addJoint(jy, pin.JointModelRZ(), eye, "theta_v")
    model.appendBodyToJoint(jt, _inertia(robot.vehicle.mass, 0.0, robot.vehicle.inertia), eye)
    parent = jt
    offset = np.array([robot.vehicle.mount[0], robot.vehicle.mount[1], 0.0])
    for i, link in enumerate(robot.links):
        j = model.addJoint(parent, pin.JointModelRZ(), pin.SE3(np.eye(3), offset), f"theta{i + 1}")
        model.appendBodyToJoint(j, _inertia(link.mass, link.com * link.length, link.inertia), eye)
        parent = j
        offset = np.array([link.length, 0.0, 0.0])
    if robot.payload.mass > 0:
        model.appendBodyToJoint(parent, pin.Inertia(robot.payload.mass, offset, np.zeros((3, 3))), eye)
    return model, model.createData()


def hcg(model: pin.Model, data: pin.Data, q: np.ndarray, qd: np.ndarray):
    """Pinocchio's H (symmetrised crba), C qd (nle - gravity) and G."""
    H = pin.crba(model, data, q).copy()
    H = np.triu(H) + np.triu(H, 1).T
    G = pin.computeGeneralizedGravity(model, data, q).copy()
    nle = pin.nonLinearEffects(model, data, q, qd).copy()
    return H, nle - G, G
