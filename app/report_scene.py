"""The report page's 3D player: the arm of a run (deflected beams, hubs, the rigid ghost) and
the kept runs' translucent arms, drawn by the explorer's own ArmScene and recorded with their
timing as viser's standalone page (`StateSerializer.as_html`: viser's client build with the
scene inside it, played with play, pause, a time scrubber and a speed choice of 0.5x-8x).

viser records a scene only from a server's scene, so one is started for the recording, on a
free port of 127.0.0.1, and stopped once the page is made (about a second). viser is imported
here only when a page is made: importing this module imports no viser.

The frames are decimated to what playback needs: at the player's slowest speed (0.5x),
FRAMES_PER_S frames per simulated second are 30 on screen each second, as the explorer draws
its arm. A long run, or one with kept runs, gets fewer if need be, so that the arms drawn in
all frames together are at most MAX_ARM_FRAMES: that bounds the page (the paper preset's is
1.2 MB, with four kept runs 4.0 MB; runs near the longest allowed, 114 s, with four kept runs
7.8 MB, tests/test_report.py) and the seconds it takes to make.
"""

from __future__ import annotations

import contextlib
import itertools
import math
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING

import numpy as np

import flexarm_core as fc

from .runs import KeptRun

if TYPE_CHECKING:
    from .explorer.scene import ArmFrames, ArmScene

FRAMES_PER_S = 60.0  # frames per simulated second (fewer only to keep MAX_ARM_FRAMES)
MAX_ARM_FRAMES = 6000  # frames × arms drawn in each, at most
MAGNIFICATION = 20.0  # the deflections drawn ×20, as the explorer starts
CLOSER = 0.6  # the camera this much of the explorer's starting distance from what it looks at


def frame_times(end: float, arms: int) -> np.ndarray:
    """The times [s] of the frames of runs lasting `end` seconds with this many arms drawn:
    evenly spaced from 0 to `end`, 1 / FRAMES_PER_S s apart or less, but at most
    MAX_ARM_FRAMES / arms of them (two at least)."""
    count = min(math.ceil(end * FRAMES_PER_S) + 1, MAX_ARM_FRAMES // arms)
    return np.linspace(0.0, end, max(count, 2))


def scene_page(result: fc.SimResult, kept: Sequence[KeptRun] = (),
               magnification: float = MAGNIFICATION) -> str:
    """viser's standalone page of the run's arm and the kept runs' arms over the longest of
    them, seen as the explorer's starting view sees them, from closer (the page's view is
    smaller)."""
    import viser  # here only: the page of a report needs it, importing this module does not

    from .explorer.scene import ArmScene, arm_frames, set_initial_view

    end = max(float(r.t[-1]) for r in (result, *(k.result for k in kept)))
    times = frame_times(end, 1 + len(kept))
    with quiet_viser():
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        arm = ArmScene(server.scene)
        arm.fit(result.config.arm)
        camera = server.initial_camera  # the explorer's starting view, from closer
        set_initial_view(camera, result.config.arm)
        camera.position = camera.look_at + CLOSER * (camera.position - camera.look_at)
        frames = arm_frames(result, times, magnification)
        draw_frame(arm, frames, 0, kept)
        recording = server.get_scene_serializer()  # the scene as drawn, then each frame
        for k, (before, t) in enumerate(itertools.pairwise(times), start=1):
            recording.insert_sleep(float(t - before))
            draw_frame(arm, frames, k, kept)
        return recording.as_html()
    finally:
        with quiet_viser():
            server.stop()


@contextlib.contextmanager
def quiet_viser() -> Iterator[None]:
    """viser says with rich that it serves at an address, and that it stopped (on stdout, or
    as output in Jupyter): not of the server that records a report's scene. rich's console is
    quiet meanwhile."""
    import rich

    console = rich.get_console()
    was_quiet, console.quiet = console.quiet, True
    try:
        yield
    finally:
        console.quiet = was_quiet


def draw_frame(arm: ArmScene, frames: ArmFrames, k: int, kept: Sequence[KeptRun]) -> None:
    """The arms in frame k: the run's (its last sample after its end) and the kept runs'."""
    arm.draw(frames, k, ghost=True)
    arm.draw_kept(kept, float(frames.times[k]), frames.magnification)
