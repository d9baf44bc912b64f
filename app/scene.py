"""The arm in the 3D view: hubs, deflected beams, elbow motor, payload and a rigid ghost.

The arm moves in the horizontal x-y plane (z up). Beams are polylines through many points of
their deflected centre lines (`beam_points`), with the modal coordinates scaled by the
deflection magnification; the ghost is the rigid arm at the reference angles.
"""

from __future__ import annotations

import math

import numpy as np
import viser
import viser.transforms as vtf

import flexarm_core as fc
from flexarm_core.model import beam_points

BEAM_POINTS = 48  # points along each beam's centre line
PLANE_Z = 0.03  # height of the arm above the grid [m]
BEAM_THICKNESS = 0.012  # drawn beam width [m]
MIN_HUB_RADIUS = 0.02  # hubs are drawn at least this big [m]
LINK1_COLOR, LINK2_COLOR = (28, 126, 214), (232, 89, 12)
HUB_COLOR, PAYLOAD_COLOR, GHOST_COLOR = (73, 80, 87), (47, 158, 68), (134, 142, 150)


def _segments(polyline: np.ndarray) -> np.ndarray:
    """(P, 2) points in the plane -> (P - 1, 2, 3) line segments at PLANE_Z."""
    points = np.column_stack([polyline, np.full(len(polyline), PLANE_Z)])
    return np.stack([points[:-1], points[1:]], axis=1)


def _along(start: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Position, length and orientation of a cylinder (axis z) from start to end in the plane."""
    d = end - start
    turn = vtf.SO3.from_z_radians(math.atan2(d[1], d[0])) @ vtf.SO3.from_y_radians(math.pi / 2)
    middle = np.array([*(start + end) / 2, PLANE_Z])
    return middle, float(np.hypot(*d)), turn.wxyz


class ArmScene:
    """Scene nodes of one session's arm, moved by `draw`."""

    def __init__(self, scene: viser.SceneApi) -> None:
        scene.add_grid("/grid", width=2.4, height=2.4, plane="xy", cell_size=0.1,
                       section_size=0.5)
        no_segments = np.zeros((BEAM_POINTS, 2, 3))
        self.beam1 = scene.add_line_segments("/arm/beam1", no_segments, LINK1_COLOR,
                                             thickness=BEAM_THICKNESS)
        self.beam2 = scene.add_line_segments("/arm/beam2", no_segments, LINK2_COLOR,
                                             thickness=BEAM_THICKNESS)
        self.shoulder = scene.add_cylinder("/arm/shoulder_hub", MIN_HUB_RADIUS, 0.05,
                                           HUB_COLOR, position=(0.0, 0.0, PLANE_Z))
        self.elbow = scene.add_cylinder("/arm/elbow_motor", MIN_HUB_RADIUS, 0.06, HUB_COLOR)
        self.payload = scene.add_icosphere("/arm/payload", 0.025, PAYLOAD_COLOR)
        self.ghost1 = scene.add_cylinder("/ghost/link1", 0.008, 1.0, GHOST_COLOR, opacity=0.35,
                                         cast_shadow=False)
        self.ghost2 = scene.add_cylinder("/ghost/link2", 0.008, 1.0, GHOST_COLOR, opacity=0.35,
                                         cast_shadow=False)
        self.label = scene.add_label("/magnification", "", position=(-0.1, -0.2, 0.0))

    def fit(self, arm: fc.ArmParams) -> None:
        """Size the hubs for an arm."""
        self.shoulder.radius = max(arm.link1.hub_radius, MIN_HUB_RADIUS)
        self.elbow.radius = max(arm.link2.hub_radius, MIN_HUB_RADIUS, 0.03)

    def draw(self, result: fc.SimResult, index: int, magnification: float,
             ghost: bool) -> None:
        """The arm at sample `index` of a result, deflections scaled by `magnification`."""
        model = result.model
        q = result.q[index].copy()
        q[2:] *= magnification
        link1, link2 = beam_points(model, q, BEAM_POINTS)
        elbow = link1[-1]
        # Each polyline starts at its joint axis, so the rigid hub is drawn too.
        self.beam1.points = _segments(np.vstack([np.zeros(2), link1]))
        self.beam2.points = _segments(np.vstack([elbow, link2]))
        self.elbow.position = (*elbow, PLANE_Z)
        self.payload.position = (*link2[-1], PLANE_Z)
        self.ghost1.visible = self.ghost2.visible = ghost
        if ghost:
            rigid = np.zeros(model.n_coords)
            rigid[:2] = result.theta_ref[index]
            ref1, ref2 = beam_points(model, rigid, 2)
            for node, start, end in ((self.ghost1, np.zeros(2), ref1[-1]),
                                     (self.ghost2, ref1[-1], ref2[-1])):
                node.position, node.height, node.wxyz = _along(start, end)
        self.label.text = f"t = {result.t[index]:.3f} s   deflections ×{magnification:g}"


def view_from_above(camera: viser.CameraHandle, arm: fc.ArmParams) -> None:
    """Look straight down on the arm's workspace (centred where maneuvers usually go)."""
    reach = arm.link1.length + arm.link2.length
    centre = (0.4 * reach, 0.3 * reach)
    camera.position = (*centre, 2.0 * reach)  # set first: it moves look_at along
    camera.look_at = (centre[0], centre[1] + 1e-3 * reach, 0.0)


def set_initial_view(camera: viser.InitialCameraConfig, arm: fc.ArmParams) -> None:
    """The starting view of every new tab: from the front and above, the whole reach in sight."""
    reach = arm.link1.length + arm.link2.length
    camera.position = (0.45 * reach, -0.9 * reach, 1.3 * reach)
    camera.look_at = (0.45 * reach, 0.3 * reach, 0.0)
