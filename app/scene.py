"""One tab's 3-D scene: the floor, the obstacles, the chair, h and the runs, seen from above.

Everything is added to ``client.scene`` (never the server-wide scene), under fixed paths:
``/world/...`` (floor, obstacles, goal, starts), ``/safety/heat`` (the heat map, an image on a
plane), ``/safety/zero`` (h = 0, thick), ``/safety/comfort`` and ``/safety/levels`` (the user's
levels, thinner), ``/runs/all`` (stored runs coloured by reward), ``/runs/live`` (the run being
driven or replayed), ``/credit/blamed`` and ``/credit/exonerated`` (failure samples), ``/chair``
and ``/joystick``. Layers keep their visibility across redraws. This module only sends what
:mod:`casl.render` and the library computed.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence

import numpy as np
import viser

from app.fitting import FloorDrawing
from app.profiles import RunView
from casl import render
from casl.world import Circle, Rectangle, Wall, World

LAYERS = ("heat", "zero", "levels", "runs", "credit")
LAYER_LABELS = {
    "heat": "Heat map of h",
    "zero": "h = 0 contour",
    "levels": "My safety levels",
    "runs": "Runs",
    "credit": "Blamed / exonerated samples",
}
_LAYER_NODES = {
    "heat": ("/safety/heat",),
    "zero": ("/safety/zero",),
    "levels": ("/safety/comfort", "/safety/levels"),
    "runs": ("/runs/all",),
    "credit": ("/credit/blamed", "/credit/exonerated"),
}

OBSTACLE_HEIGHT = 0.45
Z_HEAT, Z_CONTOUR, Z_RUNS, Z_CREDIT = 0.004, 0.02, 0.03, 0.045
Z_ASSIST = 0.32  # above the chair's body, so the predicted paths show from above
HALO_IDLE, HALO_ASSIST, HALO_CORRECTING, HALO_CRASH, HALO_GOAL = (
    (120, 120, 120), (60, 150, 230), (245, 140, 20), (210, 30, 30), (40, 170, 70))
JOYSTICK_RADIUS = 0.6  # [m] full deflection of the drag joystick


def yaw_wxyz(angle: float) -> tuple[float, float, float, float]:
    """The quaternion ``(w, x, y, z)`` of a turn by ``angle`` [rad] about +z."""
    return (math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2))


class SceneView:
    """The scene of one tab (see the module docstring). Methods may be called from any thread."""

    def __init__(self, client: viser.ClientHandle, *, radius: float = 0.35, lookahead: float = 0.3):
        self.client = client
        self.scene = client.scene
        self.radius = radius
        self.lookahead = lookahead
        self.visible = dict.fromkeys(LAYERS, True)
        self._lock = threading.Lock()
        self._nodes: dict[str, viser.SceneNodeHandle] = {}
        self._world: World | None = None
        self._halo_color: tuple[int, int, int] | None = None
        self.scene.configure_environment_map(None)  # the default one stalls the first frames
        self.scene.configure_default_lights(enabled=True, cast_shadow=False)
        self.chair = self.scene.add_frame("/chair", show_axes=False, visible=False)
        self.scene.add_cylinder("/chair/body", radius=radius, height=0.25, color=(235, 235, 228),
                                position=(0.0, 0.0, 0.125), cast_shadow=False)
        self.halo = self.scene.add_cylinder("/chair/halo", radius=radius + 0.07, height=0.02,
                                            color=HALO_IDLE, position=(0.0, 0.0, 0.01),
                                            cast_shadow=False)
        self.scene.add_box("/chair/nose", color=(40, 40, 40), dimensions=(radius * 0.9, 0.14, 0.05),
                           position=(radius * 0.45, 0.0, 0.27), cast_shadow=False)
        self.scene.add_icosphere("/chair/lookahead", radius=0.05, color=(40, 40, 40),
                                 position=(lookahead, 0.0, 0.3), cast_shadow=False)
        self._pose: tuple[float, float, float] | None = None
        self.joystick: viser.CylinderHandle | None = None
        self.knob: viser.CylinderHandle | None = None

    # -- the world ------------------------------------------------------------------------

    def draw_world(self, world: World) -> None:
        """Floor, obstacles, goal, starts and the joystick; clears every drawing of the last world."""
        with self._lock:
            for name in ("/world", "/safety", "/runs", "/credit", "/assist", "/joystick"):
                self.scene.remove_by_name(name)
            self._nodes.clear()
            self._world = world
        xmin, xmax, ymin, ymax = world.bounds
        w, d = xmax - xmin, ymax - ymin
        cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
        s = self.scene
        s.add_box("/world/floor", color=(214, 214, 208), dimensions=(w, d, 0.02),
                  position=(cx, cy, -0.011), cast_shadow=False)
        for i, ob in enumerate(world.obstacles):
            name = f"/world/obstacles/{i}"
            if isinstance(ob, Circle):
                s.add_cylinder(name, radius=ob.radius, height=OBSTACLE_HEIGHT, color=(92, 96, 110),
                               position=(*ob.center, OBSTACLE_HEIGHT / 2), cast_shadow=False)
            else:
                rect = ob.as_rectangle() if isinstance(ob, Wall) else ob
                assert isinstance(rect, Rectangle)
                s.add_box(name, color=(92, 96, 110), dimensions=(*rect.size, OBSTACLE_HEIGHT),
                          wxyz=yaw_wxyz(rect.angle), position=(*rect.center, OBSTACLE_HEIGHT / 2),
                          cast_shadow=False)
        s.add_cylinder("/world/goal", radius=world.goal.radius, height=0.03, color=(60, 190, 90),
                       opacity=0.75, position=(*world.goal.center, 0.05), cast_shadow=False)
        s.add_label("/world/goal/label", "Goal", position=(0.0, 0.0, 0.1))
        for i, start in enumerate(world.starts):
            s.add_box(f"/world/starts/{i}", color=(150, 150, 150), dimensions=(0.5, 0.06, 0.01),
                      wxyz=yaw_wxyz(start.heading), position=(start.x, start.y, 0.06),
                      cast_shadow=False)
            s.add_label(f"/world/starts/{i}/label", str(i + 1), position=(-0.3, 0.0, 0.05))
        # The drag joystick: a puck beside the floor's lower-right corner.
        jx, jy = xmax + JOYSTICK_RADIUS + 0.5, ymin + JOYSTICK_RADIUS
        self.joystick = s.add_cylinder("/joystick", radius=JOYSTICK_RADIUS, height=0.04,
                                       color=(200, 205, 215), opacity=0.9, position=(jx, jy, 0.02),
                                       cast_shadow=False)
        self.knob = s.add_cylinder("/joystick/knob", radius=0.18, height=0.06, color=(70, 80, 100),
                                   position=(0.0, 0.0, 0.05), cast_shadow=False)
        s.add_label("/joystick/label", "drag to drive", position=(-JOYSTICK_RADIUS, -JOYSTICK_RADIUS - 0.15, 0.0))
        self.chair.visible = True
        self.frame_camera(world)

    def frame_camera(self, world: World) -> None:
        """Look straight down on the whole floor (and the joystick), +y up, leaving room on the
        right for the control panel."""
        xmin, xmax, ymin, ymax = world.bounds
        xmax += 2 * JOYSTICK_RADIUS + 0.6
        w, d = xmax - xmin, ymax - ymin
        height = max(d * 1.15 / (2 * math.tan(math.radians(37.5))),
                     w * 1.6 / (2 * math.tan(math.radians(47.0))))
        cx = (xmin + xmax) / 2 + 0.17 * w
        cy = (ymin + ymax) / 2
        cam = self.client.camera
        cam.up_direction = (0.0, 1.0, 0.0)
        cam.position = (cx, cy, height)
        cam.look_at = (cx, cy, 0.0)

    # -- the chair ------------------------------------------------------------------------

    def set_pose(self, x: float, y: float, heading: float) -> bool:
        """Move the chair; returns whether anything was sent (unchanged poses are not)."""
        pose = (round(x, 4), round(y, 4), round(heading, 4))
        if pose == self._pose:
            return False
        self._pose = pose
        with self.client.atomic():
            self.chair.position = (x, y, 0.0)
            self.chair.wxyz = yaw_wxyz(heading)
        return True

    def set_halo(self, color: tuple[int, int, int]) -> None:
        if color != self._halo_color:
            self._halo_color = color
            self.halo.color = color

    def set_knob(self, dx: float, dy: float) -> None:
        if self.knob is not None:
            self.knob.position = (dx, dy, 0.05)

    # -- drawings -------------------------------------------------------------------------

    def _replace(self, path: str, node: viser.SceneNodeHandle | None) -> None:
        """Remember the node now at ``path`` (a node added under a taken name replaces the old
        one in viser), or with None remove what is there."""
        with self._lock:
            had = self._nodes.pop(path, None)
            if node is not None:
                self._nodes[path] = node
        if node is None and had is not None:
            self.scene.remove_by_name(path)

    def _visible_for(self, path: str) -> bool:
        return next((self.visible[layer] for layer, paths in _LAYER_NODES.items() if path in paths), True)

    def _lines(self, path: str, segments: np.ndarray,
               color: tuple[int, int, int] | np.ndarray, thickness: float) -> None:
        if len(segments) == 0:
            self._replace(path, None)
            return
        node = self.scene.add_line_segments(path, segments, color, thickness=thickness,
                                            thickness_units="world", visible=self._visible_for(path))
        self._replace(path, node)

    def _points(self, path: str, points: np.ndarray, color: tuple[int, int, int], size: float) -> None:
        if len(points) == 0:
            self._replace(path, None)
            return
        xyz = np.column_stack([points, np.full(len(points), Z_CREDIT)]).astype(np.float32)
        node = self.scene.add_point_cloud(path, xyz, color, point_size=size, point_shape="circle",
                                          precision="float32", visible=self._visible_for(path))
        self._replace(path, node)

    def draw_model(self, drawing: FloorDrawing | None) -> None:
        """The heat map, contours and credit markers of a model (None: remove them)."""
        if drawing is None:
            for paths in (_LAYER_NODES["heat"], _LAYER_NODES["zero"], _LAYER_NODES["levels"],
                          _LAYER_NODES["credit"]):
                for path in paths:
                    self._replace(path, None)
            return
        xmin, xmax, ymin, ymax = drawing.bounds
        with self.client.atomic():
            # viser puts an image's row 0 at the plane's -y edge; the drawing's row 0 is +y.
            heat = self.scene.add_image(
                "/safety/heat", np.ascontiguousarray(drawing.image[::-1]), xmax - xmin, ymax - ymin,
                format="png", position=((xmin + xmax) / 2, (ymin + ymax) / 2, Z_HEAT),
                cast_shadow=False, receive_shadow=False, visible=self.visible["heat"])
            self._replace("/safety/heat", heat)
            self._lines("/safety/zero", render.lift(drawing.zero, Z_CONTOUR), (20, 20, 20), 0.07)
            self._lines("/safety/comfort", render.lift(drawing.comfort, Z_CONTOUR), (30, 80, 200), 0.04)
            self._lines("/safety/levels", render.lift(drawing.levels, Z_CONTOUR), (70, 110, 160), 0.018)
            self._points("/credit/blamed", drawing.blamed, (220, 20, 60), 0.09)
            self._points("/credit/exonerated", drawing.exonerated, (255, 255, 255), 0.07)

    def draw_runs(self, runs: Sequence[RunView]) -> None:
        """Every stored run of the world as a line coloured by its reward (failures near black)."""
        if not runs:
            self._lines("/runs/all", np.zeros((0, 2, 3)), (0, 0, 0), 0.03)
            return
        colors = render.reward_colors([r.reward for r in runs])
        segments, seg_colors = [], []
        for run, color in zip(runs, colors, strict=True):
            path = render.decimate(run.states[:, :2], 0.08)
            seg = render.polyline_segments(path, Z_RUNS)
            segments.append(seg)
            seg_colors.append(np.broadcast_to(color, (len(seg), 2, 3)))
        self._lines("/runs/all", np.concatenate(segments), np.concatenate(seg_colors).astype(np.uint8), 0.03)

    def draw_trail(self, points: np.ndarray | None, color: tuple[int, int, int] = (245, 140, 20)) -> None:
        """The run being driven or replayed (None: remove it)."""
        if points is None or len(points) < 2:
            self._replace("/runs/live", None)
            return
        seg = render.polyline_segments(render.decimate(points[:, :2], 0.05), Z_RUNS + 0.005)
        self._lines("/runs/live", seg, color, 0.045)

    def draw_correction(self, asked: np.ndarray | None, applied: np.ndarray | None) -> None:
        """Where the chair would go in the next 1.5 s under the command asked (grey) and under
        the command the safety assist applies (orange); None removes them."""
        for path, points, color in (("/assist/asked", asked, (110, 110, 110)),
                                    ("/assist/applied", applied, (245, 140, 20))):
            if points is None or len(points) < 2:
                self._replace(path, None)
            else:
                self._lines(path, render.polyline_segments(points[:, :2], Z_ASSIST), color, 0.05)

    def set_layer(self, layer: str, visible: bool) -> None:
        self.visible[layer] = visible
        with self._lock:
            nodes = [self._nodes.get(p) for p in _LAYER_NODES[layer]]
        for node in nodes:
            if node is not None:
                node.visible = visible

    def has_node(self, path: str) -> bool:
        with self._lock:
            return path in self._nodes


__all__ = ["LAYERS", "LAYER_LABELS", "SceneView", "yaw_wxyz"]
