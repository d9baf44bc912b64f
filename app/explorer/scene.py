"""The arm in the 3D view: hubs, deflected beams, elbow motor, payload and a rigid ghost.

The arm moves in the horizontal x-y plane (z up). Beams are polylines through many points of
their deflected centre lines (`beam_points`), with the modal coordinates scaled by the
deflection magnification; the ghost is the rigid arm at the reference angles, two thin lines.
What a frame draws is worked out for many frames at once (`arm_frames`: arrays ready to send),
so drawing one is setting four properties (beams, ghost, elbow motor, payload), each a message
to the tab, in one group of the tab's updates, 30 times a second for every tab. Kept runs' arms,
when shown, are one more each: translucent ribbons in each run's colour, just below the current
arm.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import viser

import flexarm_core as fc
from flexarm_core.model import beam_points

from ..runs import KeptRun
from ..style import ELBOW, GHOST, HUB, PAYLOAD, SHOULDER
from .unchecked import move_unchecked, set_unchecked

BEAM_POINTS = 48  # points along each beam's centre line
PLANE_Z = 0.03  # height of the arm above the grid [m]
BEAM_THICKNESS = 0.012  # drawn beam width [m]
GHOST_THICKNESS = 0.005  # drawn width of the rigid ghost's links [m]
MIN_HUB_RADIUS = 0.02  # hubs are drawn at least this big [m]
KEPT_WIDTH = 0.012  # drawn width of a kept run's beams [m]
KEPT_OPACITY = 0.45


def _segments(segments: np.ndarray, start: np.ndarray, polyline: np.ndarray) -> None:
    """Into segments (F, P, 2, 3) (float32, what the tab is sent): the line segments at
    PLANE_Z of the polylines (F, P, 2) in the plane that start at `start` (F, 2), each
    polyline's first point."""
    segments[:, 0, 0, :2] = start
    segments[:, 1:, 0, :2] = polyline[:, :-1]
    segments[:, :, 1, :2] = polyline
    segments[..., 2] = PLANE_Z


@dataclass(frozen=True)
class ArmFrames:
    """A run's arm in frames at `times` (F of them), as the tab is sent it: both beams' line
    segments (F, 2 BEAM_POINTS, 2, 3), the rigid ghost's (F, 2, 2, 3), the elbow motor's and
    the payload's positions (F, 3)."""

    times: np.ndarray  # [s] (F,)
    magnification: float
    beams: np.ndarray
    ghost: np.ndarray
    elbow: np.ndarray
    payload: np.ndarray

    def __post_init__(self) -> None:
        for array in (self.times, self.beams, self.ghost, self.elbow, self.payload):
            array.setflags(write=False)  # the tab is sent them as they are (unchecked.py)


def sample_at(result: fc.SimResult, times: np.ndarray | float) -> np.ndarray:
    """The indices of the result's samples drawn at these times [s]: the first at or after
    each (its last sample after its end)."""
    return np.minimum(np.searchsorted(result.t, times), len(result.t) - 1)


def arm_frames(result: fc.SimResult, times: np.ndarray, magnification: float) -> ArmFrames:
    """The run's arm at these times [s] (its last sample after its end), its deflections
    scaled by `magnification`."""
    index = sample_at(result, times)
    q = result.q[index]  # (F, N), a copy
    q[:, 2:] *= magnification
    rigid = np.zeros((len(index), q.shape[1]))  # the ghost: the reference angles, undeflected
    rigid[:, :2] = result.theta_ref[index]
    link1, link2 = beam_points(result.model, q, BEAM_POINTS)
    ghost1, ghost2 = beam_points(result.model, rigid, 2)  # (its ends only)
    elbow, payload = link1[:, -1], link2[:, -1]
    shoulder = np.zeros_like(elbow)
    # Each beam starts at its joint axis, so the rigid hub is drawn too.
    beams = np.empty((len(index), 2 * BEAM_POINTS, 2, 3), np.float32)
    _segments(beams[:, :BEAM_POINTS], shoulder, link1)
    _segments(beams[:, BEAM_POINTS:], elbow, link2)
    ghost = np.empty((len(index), 2, 2, 3), np.float32)
    _segments(ghost, shoulder, np.stack([ghost1[:, -1], ghost2[:, -1]], axis=1))
    height = np.full((len(times), 1), PLANE_Z)
    return ArmFrames(np.array(times, dtype=float), magnification, beams, ghost,
                     np.hstack([elbow, height]), np.hstack([payload, height]))


class ArmScene:
    """Scene nodes of one session's arm, moved by `draw`."""

    def __init__(self, scene: viser.SceneApi) -> None:
        scene.add_grid("/grid", width=2.4, height=2.4, plane="xy", cell_size=0.1,
                       section_size=0.5)
        # Both beams in one node (one message a frame), each segment coloured by its link.
        colors = np.array([SHOULDER] * BEAM_POINTS + [ELBOW] * BEAM_POINTS, np.uint8)
        self.beams = scene.add_line_segments(
            "/arm/beams", np.zeros((2 * BEAM_POINTS, 2, 3)),
            np.repeat(colors[:, None, :], 2, axis=1), thickness=BEAM_THICKNESS)
        self.shoulder = scene.add_cylinder("/arm/shoulder_hub", MIN_HUB_RADIUS, 0.05,
                                           HUB, position=(0.0, 0.0, PLANE_Z))
        self.elbow = scene.add_cylinder("/arm/elbow_motor", MIN_HUB_RADIUS, 0.06, HUB)
        self.payload = scene.add_icosphere("/arm/payload", 0.025, PAYLOAD)
        self.ghost = scene.add_line_segments(  # just above the beams, so it is always seen
            "/ghost", np.zeros((2, 2, 3)), GHOST, thickness=GHOST_THICKNESS,
            position=(0.0, 0.0, 0.003))
        self.ghost_shown = True
        self.label = scene.add_label("/magnification", "", position=(-0.1, -0.2, 0.0))
        self.scene = scene
        self.kept: list[viser.MeshHandle] = []  # the kept runs' arms, if shown
        self.kept_colors: tuple[tuple[int, int, int], ...] = ()  # of the runs in self.kept

    def fit(self, arm: fc.ArmParams) -> None:
        """Size the hubs for an arm."""
        self.shoulder.radius = max(arm.link1.hub_radius, MIN_HUB_RADIUS)
        self.elbow.radius = max(arm.link2.hub_radius, MIN_HUB_RADIUS, 0.03)

    def draw(self, frames: ArmFrames, k: int, ghost: bool) -> None:
        """Frame k of `frames`, with the rigid ghost or without."""
        set_unchecked(self.beams, "points", frames.beams[k])
        move_unchecked(self.elbow, frames.elbow[k])
        move_unchecked(self.payload, frames.payload[k])
        if ghost != self.ghost_shown:
            self.ghost.visible = self.ghost_shown = ghost
        if ghost:
            set_unchecked(self.ghost, "points", frames.ghost[k])
        label = f"deflections ×{frames.magnification:g}"  # the time is in the playback panel
        if self.label.text != label:
            self.label.text = label

    def draw_kept(self, runs: Sequence[KeptRun], t: float, magnification: float) -> None:
        """The kept runs' arms at time t of their runs (or as they end), or none."""
        colors = tuple(run.color for run in runs)
        if colors != self.kept_colors:  # other runs: other meshes
            for mesh in self.kept:
                mesh.remove()
            self.kept, self.kept_colors = [], colors
        for i, run in enumerate(runs):
            vertices = _ribbons(_kept_arm(run.result, t, magnification))
            if i < len(self.kept):
                set_unchecked(self.kept[i], "vertices", vertices)
                continue
            self.kept.append(self.scene.add_mesh_simple(
                f"/kept_arms/{i}", vertices, _ribbon_faces(len(vertices) // 4),
                color=run.color, opacity=KEPT_OPACITY, side="double", cast_shadow=False,
                receive_shadow=False, position=(0.0, 0.0, PLANE_Z - 0.004)))


def _kept_arm(result: fc.SimResult, t: float, magnification: float) -> np.ndarray:
    """A run's deflected beams at time t (its last sample after its end): (2, P, 2), each
    from its joint axis."""
    q = result.q[int(sample_at(result, t))].copy()
    q[2:] *= magnification
    link1, link2 = beam_points(result.model, q, BEAM_POINTS)
    return np.stack([np.vstack([np.zeros(2), link1]), np.vstack([link1[-1], link2])])


def _ribbons(polylines: np.ndarray) -> np.ndarray:
    """Polylines (L, P, 2) in the plane as flat ribbons KEPT_WIDTH wide: for each segment its
    four corners (L (P - 1) 4, 3), at z = 0."""
    start, end = polylines[:, :-1], polylines[:, 1:]
    along = end - start
    normal = np.stack([-along[..., 1], along[..., 0]], axis=-1)
    normal *= 0.5 * KEPT_WIDTH / np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True),
                                            1e-12)
    corners = np.stack([start - normal, start + normal, end - normal, end + normal], axis=-2)
    corners = corners.reshape(-1, 2)
    return np.column_stack([corners, np.zeros(len(corners))]).astype(np.float32)


def _ribbon_faces(segments: int) -> np.ndarray:
    """Two triangles per segment of `_ribbons`' corners."""
    base = 4 * np.arange(segments)[:, None]
    return (base[:, None, :] + np.array([[0, 1, 2], [1, 3, 2]])).reshape(-1, 3).astype(
        np.uint32)


def view_from_above(camera: viser.CameraHandle, arm: fc.ArmParams) -> None:
    """Look straight down on the arm's workspace (centred where maneuvers usually go)."""
    reach = arm.link1.length + arm.link2.length
    centre = (0.4 * reach, 0.3 * reach)
    camera.position = (*centre, 2.0 * reach)  # set first: it moves look_at along
    camera.look_at = (centre[0], centre[1] + 1e-3 * reach, 0.0)


FRAMED_GAP_PX = 640  # the 3D view's width that the starting view frames the whole arm in
MAX_STEP_BACK = 2.5  # at most this far back


def fit_between_panels(client: viser.ClientHandle | viser.ViserServer, arm: fc.ArmParams,
                       upright: bool) -> None:
    """Start a tab's view further back from the arm, along the same line of sight, where the
    3D view between the docked panels is narrower than the starting view is framed for (a
    projector's 1024 px leaves 336 px): the whole arm in sight between them, not behind a
    panel. (Once the panels are docked, the 3D view the tab reports is the width between
    them; before, the whole window's.) An `upright` tab's view (a phone's, a tablet's: its
    panels are not docked, `portrait`) is framed, on the same line of sight, in what its
    control panel leaves free (`upright_free_area`). Done whenever the tab reports the
    starting view itself (its first pose, one its page's start sets later, a view reset),
    whichever comes first, and at once if it already has, and again for a new size of a view
    still as framed (a window resized or turned); a view the tab has turned is left as it is.
    (The server itself, in tests, has no camera.)"""
    camera = getattr(client, "camera", None)
    if camera is None:
        return
    start = starting_view(arm)
    near = 1e-3 * (arm.link1.length + arm.link2.length)  # [m] (what a browser sends back)
    framed_for: tuple[int, int] | None = None  # the size the tab's view was last framed for
    framed = start  # and that view

    def at(pose: tuple[np.ndarray, np.ndarray], view: tuple[np.ndarray, np.ndarray]) -> bool:
        return all(np.allclose(now, then, atol=near) for now, then in zip(pose, view,
                                                                           strict=True))

    def frame(camera: viser.CameraHandle) -> None:
        nonlocal framed_for, framed
        pose, size = (camera.position, camera.look_at), (camera.image_width, camera.image_height)
        resized = framed_for not in (None, size) and at(pose, framed)
        if not (at(pose, start) or resized):
            return
        view = fitted_view(camera, arm, upright)
        framed_for, framed = size, view
        if not at(pose, view):
            camera.position = view[0]
            camera.look_at = view[1]  # (moving the camera moved it along)

    camera.on_update(frame)
    with contextlib.suppress(AssertionError):  # (viser's: no camera pose yet)
        frame(camera)


def portrait(client: viser.ClientHandle | viser.ViserServer) -> bool:
    """Whether the tab's 3D view is taller than it is wide (a phone held upright), as its first
    camera pose says, before any panel is docked beside it (the server itself, in tests, has
    none)."""
    camera = getattr(client, "camera", None)
    try:
        return camera is not None and camera.image_height > camera.image_width
    except AssertionError:  # (viser's: no camera pose yet)
        return False


def fitted_view(camera: viser.CameraHandle, arm: fc.ArmParams,
                upright: bool) -> tuple[np.ndarray, np.ndarray]:
    """(camera position, look-at point) [m] of the starting view fitted to the tab's 3D view:
    further back in a view narrower than FRAMED_GAP_PX, framed in what an upright tab's
    control panel leaves free, or the starting view itself."""
    position, look_at = starting_view(arm)
    # (what a tab reports is finite, inbound.camera_is_valid, but may be any size or angle)
    width, height = (min(max(float(v), 1.0), MAX_VIEW_PX)
                     for v in (camera.image_width, camera.image_height))
    fov = camera.fov if FOV_RANGE[0] <= camera.fov <= FOV_RANGE[1] else VISER_FOV
    if upright:  # no docked results panel, and the control panel over the view
        return framed_view((position, look_at), workspace(arm), fov, (width, height),
                           upright_free_area(width, height))
    scale = min(FRAMED_GAP_PX / width, MAX_STEP_BACK)
    return look_at + max(scale, 1.0) * (position - look_at), look_at


MAX_VIEW_PX = 100_000.0  # a view's size as a tab reports it, taken as at most this [px]
VISER_FOV = np.radians(75.0)  # viser's vertical field of view, for one a tab reports outside
FOV_RANGE = (0.1, 3.0)  # [rad]
MOBILE_VIEW_PX = 576  # viser's layout for a view this wide or less (Mantine's "xs"): the
SHEET_TOP = 0.4  # control panel is a sheet over the bottom 60 % of the view, and wider,
FLOATING_PANEL_PX = 335  # a panel floating at the right (320 px and its margin)
FRAME_MARGIN_PX = 24  # the workspace framed this far inside the free area [px]


def upright_free_area(width: float, height: float) -> tuple[float, float, float, float]:
    """(left, top, right, bottom) [px] of an upright tab's 3D view not behind its control
    panel (the results are one of the panel's tabs): above a phone's sheet, or left of a
    tablet's floating panel (all of the view if that leaves too little)."""
    if width <= MOBILE_VIEW_PX:
        return 0.0, 0.0, width, SHEET_TOP * height
    if width - FLOATING_PANEL_PX < 0.4 * width:
        return 0.0, 0.0, width, height
    return 0.0, 0.0, width - FLOATING_PANEL_PX, height


def workspace(arm: fc.ArmParams) -> np.ndarray:
    """(4, 3) corners [m] of where the arm usually moves, at its height: what a view framed for
    a small screen keeps in sight (the starting view looks at its middle)."""
    reach = arm.link1.length + arm.link2.length
    x, y = (-0.15 * reach, 1.05 * reach), (-0.15 * reach, 0.75 * reach)
    return np.array([(a, b, PLANE_Z) for a in x for b in y])


def projected(points: np.ndarray, position: np.ndarray, look_at: np.ndarray, fov: float,
              size: tuple[float, float]) -> np.ndarray:
    """(n, 2) pixel coordinates (x right, y down from the top left) of world points [m] in a
    pinhole view of vertical field of view `fov` [rad] and `size` (width, height) [px] from
    `position` towards `look_at`, z up (viser's camera)."""
    forward, right, up = _view_axes(position, look_at)
    relative = points - position
    depth = relative @ forward
    focal = 0.5 * size[1] / np.tan(0.5 * fov)
    return np.column_stack([0.5 * size[0] + focal * (relative @ right) / depth,
                            0.5 * size[1] - focal * (relative @ up) / depth])


def _view_axes(position: np.ndarray, look_at: np.ndarray) -> tuple[np.ndarray, ...]:
    forward = (look_at - position) / np.linalg.norm(look_at - position)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    return forward, right, np.cross(right, forward)


def framed_view(start: tuple[np.ndarray, np.ndarray], points: np.ndarray, fov: float,
                size: tuple[float, float], area: tuple[float, float, float, float],
                ) -> tuple[np.ndarray, np.ndarray]:
    """(camera position, look-at point) [m] along the line of sight of the view `start`
    (position, look-at point) that draws the points as large as fits in `area` (left, top,
    right, bottom [px]) less FRAME_MARGIN_PX, centred in it: moved back or forward and across
    (a few rounds of fitting the points' projected box, each a nearer guess)."""
    position, look_at = (np.asarray(v, dtype=float) for v in start)
    forward, right, up = _view_axes(position, look_at)
    distance = float(np.linalg.norm(look_at - position))
    left, top, right_edge, bottom = area
    room = (max(right_edge - left - 2 * FRAME_MARGIN_PX, 1.0),
            max(bottom - top - 2 * FRAME_MARGIN_PX, 1.0))
    focal = 0.5 * size[1] / np.tan(0.5 * fov)
    for _ in range(FRAMING_ROUNDS):
        pixels = projected(points, look_at - distance * forward, look_at, fov, size)
        low, high = pixels.min(axis=0), pixels.max(axis=0)
        distance *= max((high[0] - low[0]) / room[0], (high[1] - low[1]) / room[1])
        off = (low + high) / 2 - ((left + right_edge) / 2, (top + bottom) / 2)  # [px]
        look_at = look_at + distance / focal * (off[0] * right - off[1] * up)
    return look_at - distance * forward, look_at


FRAMING_ROUNDS = 12  # (the box is within a pixel of where it ends after 4, on a phone or a tablet)


def starting_view(arm: fc.ArmParams) -> tuple[np.ndarray, np.ndarray]:
    """(camera position, the point it looks at) [m] of a new tab's view: from the front and
    above, the whole reach in sight."""
    reach = arm.link1.length + arm.link2.length
    return (np.array([0.45 * reach, -0.9 * reach, 1.3 * reach]),
            np.array([0.45 * reach, 0.3 * reach, 0.0]))


def set_initial_view(camera: viser.InitialCameraConfig, arm: fc.ArmParams) -> None:
    """The starting view of every new tab (starting_view)."""
    camera.position, camera.look_at = (tuple(v.tolist()) for v in starting_view(arm))
