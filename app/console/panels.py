"""The read-only panels of one verified browser: camera, behaviour strip, PSR, status, 3D robot.

Everything here is per client (``client.gui`` / ``client.scene``): a browser that has not
given the access token never receives any of it. The publisher renders each piece once and
calls the ``show_*`` methods of every client's ``SessionPanels`` with the same bytes.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import viser

from app.console.render import camera_placeholder, encode_jpeg
from robot.model import RobotModel

if TYPE_CHECKING:
    import pinocchio
    from pinocchio.visualize import ViserVisualizer

log = logging.getLogger(__name__)

# The wall image faces +x with its right along +y and its up along +z (robot.shadow's default
# wall: normal +x, right = (-normal) x up): the rotation taking the image plane's x, y, z to
# world y, z, x.
WALL_WXYZ = (0.5, 0.5, 0.5, 0.5)


@dataclass(frozen=True)
class RobotScene:
    """The robot's Pinocchio models for the 3D view (pinocchio.visualize.ViserVisualizer)."""

    model: pinocchio.Model
    collision_model: pinocchio.GeometryModel | None
    visual_model: pinocchio.GeometryModel
    rest: np.ndarray  # (nq,) [rad] the pose shown before the arm moves


def robot_scene(robot: str) -> RobotScene | None:
    """The 3D view's models of ``robot`` (None, logged, if they cannot be built)."""
    try:
        model = RobotModel.load(robot)
    except Exception:  # the 3D view is not worth losing the console over
        log.exception("no robot model for the 3D view")
        return None
    return RobotScene(model.model, model.collision_model, model.visual_model, np.asarray(model.rest, dtype=float))


class _ClientViewer:
    """What pinocchio's ViserVisualizer uses of its viewer (``.scene``), scoped to one client."""

    def __init__(self, client: viser.ClientHandle) -> None:
        self.scene = client.scene


def set_jpeg(handle: viser.GuiImageHandle | viser.ImageHandle, data: bytes) -> None:
    """Show already-encoded JPEG bytes (encoded once for all clients, not once per client)."""
    handle._format = "jpeg"
    handle._data = data


class SessionPanels:
    """The session panels of one client; created only after the client is verified."""

    def __init__(self, server: viser.ViserServer, client: viser.ClientHandle, robot: RobotScene | None) -> None:
        self.client = client
        gui = client.gui
        placeholder = encode_jpeg(camera_placeholder("waiting for frames"))
        self.banner = gui.add_markdown("", order=0)
        self.status = gui.add_markdown("", order=1)

        gui.main_panel.dock_left()
        gui.main_panel.set_width(340)
        self.view_panel = gui.add_panel()
        with self.view_panel.add_tab("Camera and behaviour", viser.Icon.CAMERA):
            self.label = gui.add_markdown("**gesture** –")
            self.strip = gui.add_image(np.zeros((2, 2, 3), np.uint8), format="jpeg", label=None)
            self.camera = gui.add_image(np.zeros((2, 2, 3), np.uint8), format="jpeg", label=None)
            set_jpeg(self.camera, placeholder)
        self.view_panel.dock_right()
        self.view_panel.set_width(460)

        self.psr_panel = gui.add_panel()
        with self.psr_panel.add_tab("PSR", viser.Icon.CHART_DOTS):
            self.psr = gui.add_markdown("*the PSR appears when the first phase starts*")
        self.psr_panel.dock_below(self.view_panel)
        # Look at the arm and its shadow wall from the person's side of the table.
        client.camera.position = (2.4, -1.6, 1.6)
        client.camera.look_at = (-0.2, 0.2, 0.6)

        self.server = server
        self.visualizer: ViserVisualizer | None = None
        self.set_robot(robot)
        self.wall: viser.ImageHandle | None = None
        self.floor = client.scene.add_grid("/floor", width=3.0, height=3.0, cell_size=0.25)

    def _add_robot(self, server: viser.ViserServer, client: viser.ClientHandle,
                   robot: RobotScene | None) -> ViserVisualizer | None:
        if robot is None:
            return None
        from pinocchio.visualize import ViserVisualizer

        try:
            visualizer = ViserVisualizer(robot.model, robot.collision_model, robot.visual_model)
            visualizer.initViewer(viewer=server, loadModel=False)  # the visualizer checks for a server...
            visualizer.viewer = _ClientViewer(client)  # ...but draws into this client's scene only
            visualizer.loadViewerModel(rootNodeName="/robot")
        except Exception:  # the 3D view is not worth losing the console over
            log.exception("the robot's 3D view could not be built")
            return None
        return visualizer

    def set_robot(self, robot: RobotScene | None) -> None:
        """Show this robot in the 3D view (replacing the one shown, e.g. after a robot choice)."""
        if self.visualizer is not None:
            for handle in self.visualizer.frames.values():
                handle.remove()
            for root in (self.visualizer.visualRootFrame, self.visualizer.collisionRootFrame,
                         self.visualizer.framesRootFrame):
                root.remove()
        self.visualizer = self._add_robot(self.server, self.client, robot)
        if robot is not None:
            self.show_robot(robot.rest)

    def remove(self) -> None:
        """Take every session panel off this client (it becomes the participant's screen)."""
        self.set_robot(None)
        for handle in (self.banner, self.status, self.view_panel, self.psr_panel, self.wall, self.floor):
            if handle is not None:
                handle.remove()
        self.wall = None

    def show_robot(self, q: np.ndarray) -> None:
        if self.visualizer is not None and q.shape == (self.visualizer.model.nq,):
            self.visualizer.display(q)

    def show_shadow(self, jpeg: bytes, aspect: float, centre: tuple[float, float, float], width_m: float) -> None:
        """The arm's shadow on the wall (paper Fig. 4), as a textured plane in the 3D scene."""
        if self.wall is None:
            self.wall = self.client.scene.add_image(
                "/shadow_wall", np.zeros((2, 2, 3), np.uint8), render_width=width_m, render_height=width_m / aspect,
                format="jpeg", position=centre, wxyz=WALL_WXYZ, cast_shadow=False,
            )
        set_jpeg(self.wall, jpeg)
