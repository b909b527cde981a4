"""Geometry of the cooperative scene: the two robots' frames, the grasps, the slot and the segment.

World x horizontal, y up (the package's conventions, README). Robot A (the master) stands at the world origin; robot B
(the slave) is mirrored, its vehicle CG at world ``(base_distance, 0)``: a point ``(x, y)`` of its
frame is the world point ``(d - x, y)``, an angle ``phi`` of its frame is ``pi - phi`` in the world.
A segment pose is its centre of mass and the angle ``theta`` of its long axis from world vertical
(CCW), the axis ``(-sin theta, cos theta)`` (``design.contact``'s convention); its end-face centre
lies ``L / 2`` back along that axis.
"""

from __future__ import annotations

import math

import numpy as np

import linmodel
from linmodel import N_VEHICLE
from linmodel.frames import cross2, rotation, unit

from .. import contact as _contact
from .scenario import CooperativeScenario

__all__ = ["arm_ik", "OutOfReach", "Scene", "segment_axis"]


class OutOfReach(ValueError):
    """A tip pose that the arm's links cannot reach (:func:`arm_ik`)."""


def segment_axis(theta: float) -> np.ndarray:
    """The long axis ``(-sin theta, cos theta)`` of a segment (or slot) at angle ``theta`` [rad] from
    world vertical, pointing from the end face to the far end."""
    return np.array([-math.sin(theta), math.cos(theta)])


def arm_ik(robot: linmodel.Robot, p: np.ndarray, phi: float, elbow: float = -1.0) -> np.ndarray:
    """Joint angles of a 3-link arm (vehicle at rest) putting its tip at ``p`` (own frame, m) with the
    last link at absolute angle ``phi`` (rad); ``elbow = -1``: theta_2 < 0 (elbow up, as the nominal)."""
    l1, l2, l3 = (lk.length for lk in robot.links)
    mx, my = robot.vehicle.mount
    wx, wy = p[0] - l3 * math.cos(phi) - mx, p[1] - l3 * math.sin(phi) - my
    c2 = (wx * wx + wy * wy - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    if not -1.0 <= c2 <= 1.0:
        raise OutOfReach(f"pose out of reach: wrist at ({wx:.3f}, {wy:.3f}) m, links {l1:g} + {l2:g} m")
    t2 = elbow * math.acos(c2)
    t1 = math.atan2(wy, wx) - math.atan2(l2 * math.sin(t2), l1 + l2 * math.cos(t2))
    return np.array([t1, t2, phi - t1 - t2])


class Scene:
    """Geometry of one scenario: frames, grasps, slot, segment poses <-> arm joints.

    ``alpha`` the slot axis from vertical [rad] (``-slant``), ``ys``/``xs`` the slot's axis and its
    across direction (world), ``rA``/``rB`` the grasp points (segment frame, from its centre, m),
    ``offA``/``offB`` the grasps' angle offsets (tip world angle = segment axis angle - offset),
    ``mouth`` the slot mouth centre and ``home`` the segment's centre pose when seated.
    """

    def __init__(self, sc: CooperativeScenario, robot: linmodel.Robot):
        self.sc, self.robot = sc, robot
        seg, st = sc.segment, sc.stage
        self.L, self.w, self.m, self.I = sc.length, seg.width, seg.mass, seg.inertia
        self.d = sc.scene.base_distance
        self.g = robot.world.gravity
        self.alpha = -math.radians(st.slant_deg)                     # slot axis from vertical (contact.py)
        self.ys = segment_axis(self.alpha)
        self.xs = unit(self.alpha)
        self.rA = np.array([0.0, self.L / 2])                        # grasps, segment frame from the centre
        self.rB = np.array([0.0, -self.L / 2 + seg.slave_grasp])
        # home: end face centre on the slot floor
        mouth_y = st.target_height - (self.L - st.slot_depth) * self.ys[1]
        self.mouth = np.array([st.mouth_x, mouth_y])
        self.home = self.end_pose_to_centre(self.mouth - st.slot_depth * self.ys, self.alpha)
        psi = self.alpha + math.pi / 2
        self.offA = psi - math.radians(seg.master_wrist_deg)
        self.offB = psi - (math.pi - math.radians(seg.slave_wrist_deg))
        self.site = _contact.SiteGeometry(st.slot_width, st.slot_depth, self.alpha, *self.mouth)
        self.geom = _contact.InsertionGeometry(_contact.ObjectGeometry(self.w, self.L, self.L), self.site,
                                               st.friction)

    def end_pose_to_centre(self, end: np.ndarray, theta: float) -> np.ndarray:
        """Centre pose ``(x, y, theta)`` of the segment whose end-face centre is at ``end`` (world, m)."""
        return np.array([*(np.asarray(end) + (self.L / 2) * segment_axis(theta)), theta])

    def centre_to_end(self, c: np.ndarray) -> np.ndarray:
        """End-face pose ``(x, y, theta)`` of the segment at centre pose ``c``."""
        th = c[2]
        return np.array([*(c[:2] - (self.L / 2) * segment_axis(th)), th])

    def tip_poses(self, c: np.ndarray) -> tuple[np.ndarray, float, np.ndarray, float]:
        """Master's tip (world) and slave's tip (its own frame) for segment centre pose ``c``."""
        R = rotation(c[2])
        pa = c[:2] + R @ self.rA
        pb = c[:2] + R @ self.rB
        psi = c[2] + math.pi / 2
        return pa, psi - self.offA, np.array([self.d - pb[0], pb[1]]), math.pi - (psi - self.offB)

    def joints(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Both arms' joint angles (vehicles at rest) holding the segment at centre pose ``c``."""
        pa, fa, pb, fb = self.tip_poses(c)
        return arm_ik(self.robot, pa, fa), arm_ik(self.robot, pb, fb)

    def centre_from_master(self, q: np.ndarray, dyn: linmodel.Dynamics) -> np.ndarray:
        """The segment's centre pose believed from the master's joints (forward kinematics at q)."""
        tip = dyn.tip(q)
        phi = q[2] + float(np.sum(q[N_VEHICLE:]))
        th = phi + self.offA - math.pi / 2
        return np.array([*(tip - rotation(th) @ self.rA), th])

    def chain_geometry(self) -> dict:
        """Plain floats of the scene for :func:`design.cooperative.chain.build_chain`."""
        sc = self.sc
        return {"base_distance": self.d, "mass": self.m, "inertia": self.I, "length": self.L, "width": self.w,
                "grasp_A": list(self.rA), "grasp_B": list(self.rB), "offset_A": self.offA, "offset_B": self.offB,
                "grasp_k": sc.grasp.stiffness, "grasp_d": sc.grasp.damping, "grasp_kr": sc.grasp.rot_stiffness,
                "grasp_dr": sc.grasp.rot_damping, "site_x": float(self.mouth[0]), "site_y": float(self.mouth[1]),
                "slant": self.alpha, "slot_width": sc.stage.slot_width, "slot_depth": sc.stage.slot_depth,
                "contact_k": sc.stage.contact_stiffness, "contact_d": sc.stage.contact_damping,
                "friction": sc.stage.friction, "ft_bandwidth_hz": sc.grasp.ft_bandwidth_hz}

    def expected_master_wrench(self, c: np.ndarray, FdB: np.ndarray) -> np.ndarray:
        """Wrench on the master (world) that balances the segment's weight given the slave's set point
        ``FdB`` (wrench on the slave, world): segment statics."""
        R = rotation(c[2])
        rA, rB = R @ self.rA, R @ self.rB
        FB_seg = -FdB[:2]
        MB_seg = -FdB[2]
        FA_seg = np.array([0.0, self.m * self.g]) - FB_seg
        MA_seg = -(cross2(rA, FA_seg) + cross2(rB, FB_seg) + MB_seg)
        return -np.array([*FA_seg, MA_seg])
