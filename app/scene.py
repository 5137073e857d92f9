"""One tab's 3-D scene: the floor, the obstacles, the chair, h and the runs, seen from above.

Everything is added to ``client.scene`` (never the server-wide scene), under fixed paths:
``/world/...`` (floor, obstacles, goal, starts), ``/safety/heat`` (the heat map, an image on a
plane), ``/safety/zero`` (h = 0, thick), ``/safety/comfort`` and ``/safety/levels`` (the user's
levels, thinner), ``/runs/all`` (stored runs coloured by reward), ``/runs/live`` (the run being
driven or replayed), ``/credit/blamed`` and ``/credit/exonerated`` (failure samples),
``/safety/uncertainty`` (how unsure h is, hidden at first), ``/safety/flipped`` (for a few
seconds after a refit, the outline of the floor whose sign of h it changed), ``/suggestion/chair``
and ``/suggestion/target`` (the suggested run's ghost chair and target), ``/chair`` and
``/joystick``. Layers keep their visibility across redraws. This module only sends what
:mod:`casl.drawing.render` and the library computed.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from typing import Literal

import numpy as np
import viser

from app.fitting import FloorDrawing
from app.profiles import RunView
from app.verifying import COLORS as VERIFY_RGBA
from app.verifying import VerifyDrawing
from app.viser_compat import move_node
from casl.data.world import Circle, Rectangle, Wall, World
from casl.drawing import render

LAYERS = ("heat", "zero", "levels", "runs", "credit", "uncertainty", "verify")
LAYER_LABELS = {
    "uncertainty": "Uncertainty",
    "heat": "Heat map of h",
    "zero": "h = 0 contour",
    "levels": "My safety levels",
    "runs": "Runs",
    "credit": "Blamed / exonerated samples",
    "verify": "Verify",
}
_LAYER_NODES = {
    "heat": ("/safety/heat",),
    "zero": ("/safety/zero",),
    "levels": ("/safety/comfort", "/safety/levels"),
    "runs": ("/runs/all",),
    "credit": ("/credit/blamed", "/credit/exonerated"),
    "uncertainty": ("/safety/uncertainty",),
    "verify": ("/safety/verify",),
}
# Uncertainty would hide the heat map under it; a verification takes 3-13 s of both cores, so
# it runs only while its layer is on (app.panels.layers).
HIDDEN_AT_FIRST = ("uncertainty", "verify")

OBSTACLE_HEIGHT = 0.45
# failed runs are drawn above their blamed / exonerated dots, so the black line shows through them
Z_HEAT, Z_UNCERTAINTY, Z_CONTOUR, Z_CREDIT, Z_RUNS = 0.004, 0.008, 0.02, 0.025, 0.035
GHOST_COLOR, TARGET_COLOR = (150, 110, 40), (150, 110, 40)  # the suggested run: olive
Z_VERIFY = 0.012  # the Verify layer: over the heat map, under the contours
# the metre grid: light lines just over the heat map (under every other layer) and their labels
Z_GRID, GRID_COLOR, GRID_LABEL = 0.006, (250, 250, 250), 0.16
_Anchor = Literal["bottom-left", "bottom-center", "center-right", "bottom-right"]
Z_ASSIST = 0.32  # above the chair's body, so the predicted paths show from above
HALO_IDLE, HALO_ASSIST, HALO_CORRECTING, HALO_CRASH, HALO_GOAL = (
    (120, 120, 120),
    (60, 150, 230),
    (245, 140, 20),
    (210, 30, 30),
    (40, 170, 70),
)
JOYSTICK_RADIUS = 0.6  # [m] full deflection of the drag joystick
PANEL_PX = 420  # [px] the control panel's width, right of the floor, with its margin
LEGEND_ROW = 0.36  # [m] between the rows of the legend below the floor
FLIP_COLOR, FLIP_SECONDS = (250, 200, 0), 4.0  # the outline of what a refit turned over
LEGEND_COLUMNS = 3
VERIFY_COLORS = {  # as app.verifying draws them
    name: (int(c[0]), int(c[1]), int(c[2]))
    for name, c in zip(("unknown", "violated", "false-safe"), VERIFY_RGBA[1:], strict=True)
}
ASKED_COLOR, APPLIED_COLOR, TRAIL_COLOR = (110, 110, 110), (245, 140, 20), (245, 140, 20)
# (kind, colour, words): the one legend of everything that can appear on the floor, layers off or
# on. Entries of different meanings look different: the h = 0 line is thick and solid, a failed
# run thin and dashed; the ghost chair is olive, the uncertainty tint violet.
LEGEND: tuple[tuple[str, tuple[int, int, int], str], ...] = (
    ("box", render.UNSAFE_DARK, "unsafe: a crash taught it"),
    ("box", render.SAFE_DARK, "safe: your runs taught it"),
    ("hatch", (0, 0, 0), "hatched: no evidence here"),
    ("line", (20, 20, 20), "thick black: h = 0"),
    ("line", (30, 80, 200), 'blue: your "too close"'),
    ("ramp", (0, 0, 0), "runs: close → relaxed"),
    ("dashed", render.FAILURE_COLOR, "dashed: a crashed run"),
    ("dot", (220, 20, 60), "red dot: blamed moment"),
    ("dot", (255, 255, 255), "white dot: not blamed"),
    ("line", FLIP_COLOR, "yellow: changed just now"),
    ("tint", (120, 40, 170), "violet: unsure, low → high"),
    ("ghost", (150, 110, 40), "olive: suggested run"),
    ("chair", (40, 40, 40), "chair: arrowhead = front"),
    ("trail", TRAIL_COLOR, "orange: the run now"),
    ("paths", APPLIED_COLOR, "grey/orange: asked/assist"),
    ("box", VERIFY_COLORS["violated"], "Verify: violated"),
    ("box", VERIFY_COLORS["unknown"], "Verify: unknown"),
    ("box", VERIFY_COLORS["false-safe"], "Verify: false-safe"),
)
LEGEND_ROWS = -(-len(LEGEND) // LEGEND_COLUMNS)


ARROW_WIDTH = 0.55  # an arrowhead's width, of its length: its tip is then its one sharp corner


def arrowhead(length: float) -> tuple[np.ndarray, np.ndarray]:
    """A flat triangle pointing along +x, its tip at ``x = length / 2``, ``ARROW_WIDTH`` of its
    length wide: ``(vertices, faces)``. Slender, so that the tip (31 degrees) is its sharpest
    corner: one wider than long has its sharpest corners at the back and reads as pointing
    sideways (the second suggestion's ghost chair seemed to face away from its ring)."""
    half = ARROW_WIDTH * length / 2
    vertices = np.array(
        [[length / 2, 0.0, 0.0], [-length / 2, half, 0.0], [-length / 2, -half, 0.0]],
        dtype=np.float32,
    )
    return vertices, np.array([[0, 1, 2]], dtype=np.uint32)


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
        self.visible = {layer: layer not in HIDDEN_AT_FIRST for layer in LAYERS}
        self._lock = threading.Lock()
        self._nodes: dict[str, viser.SceneNodeHandle] = {}
        self._colors: dict[str, tuple[int, int, int]] = {}  # of the lines _retrace redraws
        self._trail = render.Decimator(0.05)  # the live trail's, read five times a second
        self._world: World | None = None
        self._halo_color: tuple[int, int, int] | None = None
        self.scene.configure_environment_map(None)  # the default one stalls the first frames
        self.scene.configure_default_lights(enabled=True, cast_shadow=False)
        self.chair = self.scene.add_frame("/chair", show_axes=False, visible=False)
        self.scene.add_cylinder(
            "/chair/body",
            radius=radius,
            height=0.25,
            color=(235, 235, 228),
            position=(0.0, 0.0, 0.125),
            cast_shadow=False,
        )
        self.halo = self.scene.add_cylinder(
            "/chair/halo",
            radius=radius + 0.07,
            height=0.02,
            color=HALO_IDLE,
            position=(0.0, 0.0, 0.01),
            cast_shadow=False,
        )
        self.scene.add_box(
            "/chair/nose",
            color=(40, 40, 40),
            dimensions=(radius * 0.55, 0.1, 0.05),
            position=(radius * 0.3, 0.0, 0.27),
            cast_shadow=False,
        )
        tip, faces = arrowhead(radius * 0.9)  # the front: an arrowhead on the seat
        self.scene.add_mesh_simple(
            "/chair/front",
            tip,
            faces,
            color=(40, 40, 40),
            side="double",
            position=(radius * 0.45, 0.0, 0.27),
            cast_shadow=False,
            receive_shadow=False,
        )
        self.scene.add_icosphere(
            "/chair/lookahead",
            radius=0.05,
            color=(40, 40, 40),
            position=(lookahead, 0.0, 0.3),
            cast_shadow=False,
        )
        self._pose: tuple[float, float, float] | None = None
        self.camera_position: tuple[float, float, float] | None = None
        self.legend: list[viser.LabelHandle] = []  # the legend's words, on the floor plane
        self.joystick: viser.CylinderHandle | None = None
        self.knob: viser.CylinderHandle | None = None

    # -- the world ------------------------------------------------------------------------

    def draw_world(self, world: World) -> None:
        """Floor, obstacles, goal, starts and the joystick; clears every drawing of the last
        world."""
        with self._lock:
            for name in ("/world", "/safety", "/runs", "/credit", "/assist", "/joystick"):
                self.scene.remove_by_name(name)
            self._nodes.clear()
            self._world = world
        xmin, xmax, ymin, ymax = world.bounds
        w, d = xmax - xmin, ymax - ymin
        cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
        s = self.scene
        s.add_box(
            "/world/floor",
            color=(214, 214, 208),
            dimensions=(w, d, 0.02),
            position=(cx, cy, -0.011),
            cast_shadow=False,
        )
        self._metre_grid(world)
        for i, ob in enumerate(world.obstacles):
            name = f"/world/obstacles/{i}"
            if isinstance(ob, Circle):
                s.add_cylinder(
                    name,
                    radius=ob.radius,
                    height=OBSTACLE_HEIGHT,
                    color=(92, 96, 110),
                    position=(*ob.center, OBSTACLE_HEIGHT / 2),
                    cast_shadow=False,
                )
            else:
                rect = ob.as_rectangle() if isinstance(ob, Wall) else ob
                assert isinstance(rect, Rectangle)
                s.add_box(
                    name,
                    color=(92, 96, 110),
                    dimensions=(*rect.size, OBSTACLE_HEIGHT),
                    wxyz=yaw_wxyz(rect.angle),
                    position=(*rect.center, OBSTACLE_HEIGHT / 2),
                    cast_shadow=False,
                )
        s.add_cylinder(
            "/world/goal",
            radius=world.goal.radius,
            height=0.03,
            color=(60, 190, 90),
            opacity=0.75,
            position=(*world.goal.center, 0.05),
            cast_shadow=False,
        )
        s.add_label("/world/goal/label", "Goal", position=(0.0, 0.0, 0.1))
        tip, faces = arrowhead(0.22)
        for i, start in enumerate(world.starts):  # an arrow: where the chair starts, facing where
            s.add_box(
                f"/world/starts/{i}",
                color=(120, 120, 120),
                dimensions=(0.4, 0.06, 0.01),
                wxyz=yaw_wxyz(start.heading),
                position=(start.x, start.y, 0.06),
                cast_shadow=False,
            )
            s.add_mesh_simple(
                f"/world/starts/{i}/head",
                tip,
                faces,
                color=(120, 120, 120),
                side="double",
                position=(0.3, 0.0, 0.0),
                cast_shadow=False,
                receive_shadow=False,
            )
            s.add_label(f"/world/starts/{i}/label", str(i + 1), position=(-0.3, 0.0, 0.05))
        # The drag joystick: a puck beside the floor's lower-right corner.
        jx, jy = xmax + JOYSTICK_RADIUS + 0.5, ymin + JOYSTICK_RADIUS
        self.joystick = s.add_cylinder(
            "/joystick",
            radius=JOYSTICK_RADIUS,
            height=0.04,
            color=(200, 205, 215),
            opacity=0.9,
            position=(jx, jy, 0.02),
            cast_shadow=False,
        )
        self.knob = s.add_cylinder(
            "/joystick/knob",
            radius=0.18,
            height=0.06,
            color=(70, 80, 100),
            position=(0.0, 0.0, 0.05),
            cast_shadow=False,
        )
        s.add_label(
            "/joystick/label",
            "drag to drive",
            position=(-JOYSTICK_RADIUS, -JOYSTICK_RADIUS - 0.15, 0.0),
        )
        self.draw_legend(world)
        self.chair.visible = True
        self.frame_camera(world)

    def _metre_grid(self, world: World) -> None:
        """A light line every metre across the floor, numbered along its top (x) and left (y)
        edges (``self.grid_labels``): the words that name places on the floor (the Verify
        line's "x 1.20-1.50 y 2.30-2.60") can be found on it."""
        xmin, xmax, ymin, ymax = world.bounds
        xs = np.arange(math.ceil(xmin), math.floor(xmax) + 1)
        ys = np.arange(math.ceil(ymin), math.floor(ymax) + 1)
        inner_x, inner_y = xs[(xs > xmin) & (xs < xmax)], ys[(ys > ymin) & (ys < ymax)]
        segments = np.array(
            [[(x, ymin, Z_GRID), (x, ymax, Z_GRID)] for x in inner_x]
            + [[(xmin, y, Z_GRID), (xmax, y, Z_GRID)] for y in inner_y],
            dtype=np.float32,
        ).reshape(-1, 2, 3)
        top, left = ymax + 0.06, xmin - 0.06
        labels: list[tuple[str, str, tuple[float, float], _Anchor]] = [
            (f"x{i}", f"x {x:g} m" if i == 0 else f"{x:g}", (float(x), top), "bottom-center")
            for i, x in enumerate(xs)
        ]
        labels[0] = (*labels[0][:3], "bottom-left")
        labels += [(f"y{j}", f"{y:g}", (left, float(y)), "center-right") for j, y in enumerate(ys)]
        labels.append(("y_unit", "y m", (left, top), "bottom-right"))
        self.grid_labels: list[viser.LabelHandle] = []
        with self.client.atomic():
            if len(segments):
                grid = self.scene.add_line_segments(
                    "/world/grid", segments, GRID_COLOR, thickness=0.015, thickness_units="world"
                )
                self._replace("/world/grid", grid)
            for name, text, (x, y), anchor in labels:
                self.grid_labels.append(
                    self.scene.add_label(
                        f"/world/grid_labels/{name}",
                        text,
                        position=(x, y, 0.0),
                        anchor=anchor,
                        font_size_mode="scene",
                        font_scene_height=GRID_LABEL,
                    )
                )

    def draw_legend(self, world: World) -> None:
        """The legend of the floor, on the floor's own plane just below it (so it is always in
        view with the floor, and scales with it): rows of three swatches, each with its words,
        sent in one message so the words come with their swatches."""
        xmin, xmax, ymin, _ = world.bounds
        col = (xmax - xmin) / LEGEND_COLUMNS
        self.legend = []
        with self.client.atomic():
            for i, (kind, color, text) in enumerate(LEGEND):
                x = xmin + 0.15 + col * (i % LEGEND_COLUMNS)
                y = ymin - LEGEND_ROW * (0.8 + i // LEGEND_COLUMNS)
                self._swatch(f"/world/legend/{i}", kind, color, (x, y))
                self.legend.append(
                    self.scene.add_label(
                        f"/world/legend/words/{i}",
                        text,
                        position=(x + 0.25, y, 0.0),
                        font_size_mode="scene",
                        font_scene_height=0.18,
                        anchor="center-left",
                    )
                )

    def _swatch(
        self, name: str, kind: str, color: tuple[int, int, int], at: tuple[float, float]
    ) -> None:
        """One legend swatch of ``kind`` centred at ``at`` on the floor plane."""
        s = self.scene
        x, y = at
        flat = {"cast_shadow": False, "receive_shadow": False}
        if kind == "box":
            s.add_box(
                name, color=color, dimensions=(0.32, 0.22, 0.01), position=(x, y, 0.0), **flat
            )
        elif kind in ("hatch", "tint"):
            if kind == "hatch":
                image = render.shade_unexplored(
                    np.full((16, 24, 3), 250, np.uint8), np.zeros((16, 24), bool), stripe=4
                )
            else:  # the uncertainty's scale: clear (sure) to strong violet (unsure)
                ramp = np.linspace(0.0, 1.0, 24)[None, :, None]
                image = np.round(250 - (250 - np.array(color)) * ramp * 0.86).astype(np.uint8)
                image = np.ascontiguousarray(np.broadcast_to(image, (16, 24, 3)))
            s.add_image(name, image, 0.32, 0.22, format="png", position=(x, y, 0.0), **flat)
        elif kind in ("line", "trail"):
            width = 0.07 if kind == "line" else 0.045
            s.add_box(
                name, color=color, dimensions=(0.36, width, 0.01), position=(x, y, 0.0), **flat
            )
        elif kind == "dashed":
            xs = np.array([-0.18, -0.1, -0.04, 0.04, 0.1, 0.18])
            seg = np.stack(
                [
                    np.column_stack([xs[0::2], np.zeros(3), np.zeros(3)]),
                    np.column_stack([xs[1::2], np.zeros(3), np.zeros(3)]),
                ],
                axis=1,
            )
            s.add_line_segments(
                name,
                seg.astype(np.float32),
                color,
                thickness=0.03,
                thickness_units="world",
                position=(x, y, 0.0),
            )
        elif kind == "paths":
            for k, (dy, c) in enumerate(((0.05, ASKED_COLOR), (-0.05, color))):
                s.add_box(
                    f"{name}/{k}",
                    color=c,
                    dimensions=(0.36, 0.04, 0.01),
                    position=(x, y + dy, 0.0),
                    **flat,
                )
        elif kind == "ramp":
            ts = np.linspace(0.0, 1.0, 7)
            colors = render.reward_colors(ts)
            pts = np.column_stack([-0.18 + 0.36 * ts, np.zeros(7), np.zeros(7)])
            seg = np.stack([pts[:-1], pts[1:]], axis=1).astype(np.float32)
            s.add_line_segments(
                name,
                seg,
                np.stack([colors[:-1], colors[1:]], axis=1),
                thickness=0.06,
                thickness_units="world",
                position=(x, y, 0.0),
            )
        elif kind in ("ghost", "chair"):  # a disc with its arrowhead, as drawn on the floor
            body, opacity = ((235, 235, 228), None) if kind == "chair" else (color, 0.45)
            s.add_cylinder(
                name,
                radius=0.13,
                height=0.01,
                color=body,
                opacity=opacity,
                position=(x - 0.04, y, 0.0),
                **flat,
            )
            tip, faces = arrowhead(0.18)
            s.add_mesh_simple(
                f"{name}/front",
                tip,
                faces,
                color=color if kind == "ghost" else (40, 40, 40),
                side="double",
                position=(0.05, 0.0, 0.01),
                **flat,
            )
            if kind == "ghost":  # and the target ring
                angle = np.linspace(0.0, 2.0 * np.pi, 17)
                ring = np.column_stack([0.16 + 0.06 * np.cos(angle), 0.06 * np.sin(angle)])
                s.add_line_segments(
                    f"{name}/ring",
                    render.polyline_segments(ring, 0.01),
                    color,
                    thickness=0.025,
                    thickness_units="world",
                )
        else:  # a dot, ringed in grey so that a white one shows on a white page
            s.add_cylinder(
                name,
                radius=0.11,
                height=0.01,
                color=(110, 110, 110),
                position=(x, y, 0.0),
                cast_shadow=False,
            )
            s.add_cylinder(
                f"{name}/dot",
                radius=0.08,
                height=0.012,
                color=color,
                position=(0.0, 0.0, 0.001),
                cast_shadow=False,
            )

    def frame_camera(self, world: World) -> None:
        """Look straight down on the whole floor (with the joystick on its right, the legend
        below and the metre grid's numbers on its left and top), +y up, in the part of the window
        left of the control panel (:data:`PANEL_PX` wide): at 1024 px the puck stays clear of the
        panel. Uses the window's size and field of view as the browser reported them (else a 1400 x
        900 window's)."""
        xmin, xmax, ymin, ymax = world.bounds
        xmax += 2 * JOYSTICK_RADIUS + 0.6
        ymin -= LEGEND_ROW * (LEGEND_ROWS + 0.4)
        xmin -= 2.5 * GRID_LABEL  # the metre grid's numbers left of the floor and above it
        ymax += 1.5 * GRID_LABEL
        w, d = xmax - xmin, ymax - ymin
        cam = self.client.camera
        try:  # viser asserts the browser has reported its camera
            width, height_px, fov = float(cam.image_width), float(cam.image_height), float(cam.fov)
        except (AssertionError, TypeError):
            width, height_px, fov = 0.0, 0.0, 0.0
        if width <= 0 or height_px <= 0 or fov <= 0:
            width, height_px, fov = 1400.0, 900.0, math.radians(75.0)
        t_v = math.tan(fov / 2)
        t_h = t_v * width / height_px
        usable = max(0.35, (width - PANEL_PX) / width)  # the share of the width left of the panel
        height = max(d * 1.1 / (2 * t_v), w * 1.06 / (2 * usable * t_h))
        cx = (xmin + xmax) / 2 + height * t_h * (1 - usable)
        cy = (ymin + ymax) / 2
        cam.up_direction = (0.0, 1.0, 0.0)
        cam.position = (cx, cy, height)
        cam.look_at = (cx, cy, 0.0)
        self.camera_position = (cx, cy, height)

    # -- the chair ------------------------------------------------------------------------

    def set_pose(self, x: float, y: float, heading: float, *, grouped: bool = False) -> bool:
        """Move the chair; returns whether anything was sent (unchanged poses are not).
        ``grouped``: the caller already holds this tab's messages (the tick does)."""
        pose = (round(x, 4), round(y, 4), round(heading, 4))
        if pose == self._pose:
            return False
        self._pose = pose
        if grouped:  # the tick holds every tab's messages already (app.viser_compat.one_wake)
            move_node(self.chair, (x, y, 0.0), yaw_wxyz(heading))
            return True
        with self.client.atomic():  # one wake of viser's event loop for both messages
            move_node(self.chair, (x, y, 0.0), yaw_wxyz(heading))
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
        return next(
            (self.visible[layer] for layer, paths in _LAYER_NODES.items() if path in paths), True
        )

    def _lines(
        self,
        path: str,
        segments: np.ndarray,
        color: tuple[int, int, int] | np.ndarray,
        thickness: float,
    ) -> None:
        if len(segments) == 0:
            self._replace(path, None)
            return
        node = self.scene.add_line_segments(
            path,
            segments,
            color,
            thickness=thickness,
            thickness_units="world",
            visible=self._visible_for(path),
        )
        self._replace(path, node)

    def _retrace(
        self, path: str, segments: np.ndarray, color: tuple[int, int, int], thickness: float
    ) -> None:
        """:meth:`_lines` of one colour for a line redrawn five times a second (the live trail,
        the assist's paths): the node at ``path`` gets new points (56 us for 200 segments)
        rather than a new node (590 us in viser 1.1), and a new colour only when it changed."""
        with self._lock:
            node = self._nodes.get(path)
        if not isinstance(node, viser.LineSegmentsHandle) or len(segments) == 0:
            self._lines(path, segments, color, thickness)
            self._colors[path] = color
            return
        with self.client.atomic():
            node.points = segments
            if self._colors.get(path) != color:
                node.colors = np.array(color, dtype=np.uint8)
                self._colors[path] = color

    def _points(
        self, path: str, points: np.ndarray, color: tuple[int, int, int], size: float
    ) -> None:
        if len(points) == 0:
            self._replace(path, None)
            return
        xyz = np.column_stack([points, np.full(len(points), Z_CREDIT)]).astype(np.float32)
        node = self.scene.add_point_cloud(
            path,
            xyz,
            color,
            point_size=size,
            point_shape="circle",
            precision="float32",
            visible=self._visible_for(path),
        )
        self._replace(path, node)

    def draw_model(self, drawing: FloorDrawing | None) -> None:
        """The heat map, contours and credit markers of a model (None: remove them)."""
        if drawing is None:
            for paths in (
                _LAYER_NODES["heat"],
                _LAYER_NODES["zero"],
                _LAYER_NODES["levels"],
                _LAYER_NODES["credit"],
                _LAYER_NODES["uncertainty"],
            ):
                for path in paths:
                    self._replace(path, None)
            self._replace("/safety/flipped", None)
            return
        with self.client.atomic():
            self._floor_image("/safety/heat", "heat", drawing.image, drawing.bounds, Z_HEAT)
            if drawing.uncertainty is None:
                self._replace("/safety/uncertainty", None)
            else:
                self._floor_image(
                    "/safety/uncertainty",
                    "uncertainty",
                    drawing.uncertainty,
                    drawing.bounds,
                    Z_UNCERTAINTY,
                )
            self._lines("/safety/zero", render.lift(drawing.zero, Z_CONTOUR), (20, 20, 20), 0.07)
            self._lines(
                "/safety/comfort", render.lift(drawing.comfort, Z_CONTOUR), (30, 80, 200), 0.04
            )
            self._lines(
                "/safety/levels", render.lift(drawing.levels, Z_CONTOUR), (70, 110, 160), 0.018
            )
            self._points("/credit/blamed", drawing.blamed, (220, 20, 60), 0.09)
            self._points("/credit/exonerated", drawing.exonerated, (255, 255, 255), 0.07)
            self._flash_flips(drawing.flipped)

    def _flash_flips(self, segments: np.ndarray | None) -> None:
        """Outline for :data:`FLIP_SECONDS` the floor whose sign of h the last refit changed."""
        if segments is None or len(segments) == 0:
            self._replace("/safety/flipped", None)
            return
        self._lines("/safety/flipped", render.lift(segments, Z_CONTOUR + 0.004), FLIP_COLOR, 0.05)
        shown = self.node("/safety/flipped")

        def fade() -> None:
            with self._lock:
                still = self._nodes.get("/safety/flipped") is shown
            if still:
                self._replace("/safety/flipped", None)

        timer = threading.Timer(FLIP_SECONDS, fade)
        timer.daemon = True
        timer.start()

    def draw_verify(self, drawing: VerifyDrawing | None) -> None:
        """The *Verify* layer: violated, unknown and false-safe floor (None: remove it)."""
        if drawing is None:
            self._replace("/safety/verify", None)
            return
        self._floor_image("/safety/verify", "verify", drawing.image, drawing.bounds, Z_VERIFY)

    def _floor_image(
        self,
        path: str,
        layer: str,
        image: np.ndarray,
        bounds: tuple[float, float, float, float],
        z: float,
    ) -> None:
        """An RGBA image ``(ny, nx, 4)`` (row 0 = largest y) over the floor ``bounds`` at height
        ``z``, shown as its layer is."""
        xmin, xmax, ymin, ymax = bounds
        node = self.scene.add_image(
            path,
            np.ascontiguousarray(image[::-1]),  # viser puts an image's row 0 at the -y edge
            xmax - xmin,
            ymax - ymin,
            format="png",
            position=((xmin + xmax) / 2, (ymin + ymax) / 2, z),
            cast_shadow=False,
            receive_shadow=False,
            visible=self.visible[layer],
        )
        self._replace(path, node)

    def draw_runs(self, runs: Sequence[RunView]) -> None:
        """Every stored run of the world as a line coloured by its reward (failures near black)."""
        if not runs:
            self._lines("/runs/all", np.zeros((0, 2, 3)), (0, 0, 0), 0.03)
            return
        rewards = np.array([r.reward for r in runs], dtype=float)
        fitted = np.isfinite(rewards)  # a stopped run nobody rated has no reward: drawn grey
        colors = np.full((len(runs), 3), 150, dtype=np.uint8)
        if fitted.any():
            colors[fitted] = render.reward_colors(rewards[fitted])
        segments, seg_colors = [], []
        for run, color in zip(runs, colors, strict=True):
            path = render.decimate(run.states[:, :2], 0.08)
            seg = render.polyline_segments(path, Z_RUNS)
            if run.failed:  # dashed, so that it does not read as the thick, solid h = 0 line
                seg = seg[::2]
            segments.append(seg)
            seg_colors.append(np.broadcast_to(color, (len(seg), 2, 3)))
        self._lines(
            "/runs/all", np.concatenate(segments), np.concatenate(seg_colors).astype(np.uint8), 0.03
        )

    def draw_trail(
        self, points: np.ndarray | None, color: tuple[int, int, int] = TRAIL_COLOR
    ) -> None:
        """The run being driven or replayed (None: remove it)."""
        if points is None or len(points) < 2:
            self._replace("/runs/live", None)
            return
        kept = self._trail.update(points[:, :2])  # only the points added since the last call
        self._retrace("/runs/live", render.polyline_segments(kept, Z_RUNS + 0.005), color, 0.045)

    def draw_correction(self, asked: np.ndarray | None, applied: np.ndarray | None) -> None:
        """Where the chair would go in the next 1.5 s under the command asked (grey) and under
        the command the safety assist applies (orange); None removes them."""
        for path, points, color in (
            ("/assist/asked", asked, ASKED_COLOR),
            ("/assist/applied", applied, APPLIED_COLOR),
        ):
            if points is None or len(points) < 2:
                self._replace(path, None)
            else:
                self._retrace(path, render.polyline_segments(points[:, :2], Z_ASSIST), color, 0.05)

    def draw_suggestion(
        self, pose: tuple[float, float, float] | None, target: tuple[float, float, float] | None
    ) -> None:
        """A ghost chair at the suggested start ``(x, y, heading)`` and a ring round its target
        ``(x, y, radius)``; None removes them."""
        if pose is None or target is None:
            self._replace("/suggestion/chair", None)
            self._replace("/suggestion/target", None)
            return
        x, y, heading = pose
        with self.client.atomic():
            ghost = self.scene.add_frame(
                "/suggestion/chair", show_axes=False, position=(x, y, 0.0), wxyz=yaw_wxyz(heading)
            )
            self.scene.add_cylinder(
                "/suggestion/chair/body",
                radius=self.radius,
                height=0.12,
                color=GHOST_COLOR,
                opacity=0.45,
                position=(0.0, 0.0, 0.06),
                cast_shadow=False,
                receive_shadow=False,
            )
            tip, faces = arrowhead(self.radius * 0.9)
            self.scene.add_mesh_simple(
                "/suggestion/chair/front",
                tip,
                faces,
                color=GHOST_COLOR,
                side="double",
                position=(self.radius * 0.45, 0.0, 0.13),
                cast_shadow=False,
                receive_shadow=False,
            )
            self._replace("/suggestion/chair", ghost)
            tx, ty, r = target
            angle = np.linspace(0.0, 2.0 * np.pi, 49)
            ring = np.column_stack([tx + r * np.cos(angle), ty + r * np.sin(angle)])
            self._lines(
                "/suggestion/target", render.polyline_segments(ring, Z_RUNS), TARGET_COLOR, 0.06
            )

    def node(self, path: str) -> viser.SceneNodeHandle | None:
        """The node drawn at ``path``, if any (tests read positions off it)."""
        with self._lock:
            return self._nodes.get(path)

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
