"""``casl view MODEL [--dataset D] [--host 127.0.0.1] [--port 8080]``: a 3-D model in a viser
scene.

It shows the surface ``{h = level}`` (scikit-image's marching cubes on a grid of ``h``,
:mod:`casl.drawing.level_surface`), a *Level* slider that redraws it, and with ``--dataset`` the
runs coloured by label (safe teal, daring orange, failed grey) and their failure samples, blamed in
red and exonerated in blue. The maths is the library's; this module only draws it. Registered on the
``casl`` command line through the ``casl.commands`` entry points, as ``casl serve`` is.
"""

from __future__ import annotations

import argparse
import signal
import threading
from pathlib import Path
from typing import Any

from app.binding import check_bindable
from app.cli import port_number

SURFACE_COLOR = (196, 42, 38)


class ModelView:
    """The viser server of one model (and optionally its dataset); :meth:`close` stops it."""

    def __init__(
        self,
        model_path: str | Path,
        dataset_path: str | Path | None = None,
        *,
        host: str,
        port: int,
    ):
        import numpy as np
        import viser

        import casl
        from app.viser_compat import refuse_share_tunnel
        from casl.core.model import SafetyModel
        from casl.drawing.level_surface import (
            blame_points,
            level_grid,
            require_3d,
            run_segments,
            view_box,
        )

        model = casl.load_model(model_path)
        if not isinstance(model, SafetyModel):
            raise casl.InvalidModel("casl view draws a positional model (casl.model/v2)")
        require_3d(model)
        dataset = casl.load_dataset(dataset_path) if dataset_path is not None else None
        if dataset is not None and dataset.dynamics != model.dynamics:
            raise casl.InvalidConfig(
                f"the dataset's runs are {dataset.dynamics!r}, the model's {model.dynamics!r}"
            )
        self.model = model
        self.grid = level_grid(model, dataset)
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.gui.configure_theme(show_share_button=False, show_logo=False)
        refuse_share_tunnel(self.server)
        scene = self.server.scene
        scene.configure_environment_map(None)  # the default one stalls the first frames
        self._lock = threading.Lock()
        lo, hi = view_box(model, dataset)
        self._centre = (lo + hi) / 2.0
        self._extent = float(np.max(hi - lo))
        self.server.on_client_connect(self._aim)
        if dataset is not None:
            segments, colors = run_segments(model, dataset)
            scene.add_line_segments(
                "/runs", segments, colors, thickness=3, thickness_units="screen"
            )
            points, point_colors, blamed = blame_points(model, dataset)
            if len(points):
                scene.add_point_cloud("/failure_samples", points, point_colors, point_size=0.008)
            self.blamed = int(blamed.sum())
            self.exonerated = int((~blamed).sum())
        gui = self.server.gui
        gui.add_markdown(self._legend(dataset is not None))
        step = max((self.grid.high - self.grid.low) / 200.0, 1e-6)
        self.gui_level = gui.add_slider(
            "Level",
            min=round(self.grid.low, 3),
            max=round(self.grid.high, 3),
            step=round(step, 6),
            initial_value=0.0 if self.grid.low < 0 < self.grid.high else self.grid.low,
            hint="the surface h = level",
        )
        self.gui_surface = gui.add_markdown("")
        self.gui_level.on_update(lambda _: self.draw(float(self.gui_level.value)))
        self.draw(float(self.gui_level.value))

    def _aim(self, client: Any) -> None:
        """Each tab's camera on the data, from above and in front, z up."""
        import numpy as np

        cam = client.camera
        cam.up_direction = (0.0, 0.0, 1.0)
        cam.position = tuple((self._centre + self._extent * np.array([0.5, -0.75, 0.45])).tolist())
        cam.look_at = tuple(self._centre.tolist())

    def _legend(self, with_runs: bool) -> str:
        text = f"**h = level** of `{self.model.dynamics}` ({len(self.model.centers)} centres)"
        if with_runs:
            text += (
                f"  \nruns: safe teal, daring orange, failed grey; failure samples: "
                f"{self.blamed} blamed (red), {self.exonerated} exonerated (blue)"
            )
        return text

    def draw(self, level: float) -> None:
        """The surface ``{h = level}`` and its readout."""
        with self._lock:
            vertices, faces = self.grid.surface(level)
            if len(faces):
                self.server.scene.add_mesh_simple(
                    "/surface",
                    vertices.astype("float32"),
                    faces.astype("uint32"),
                    color=SURFACE_COLOR,
                    opacity=0.45,
                    side="double",
                )
                said = f"{len(faces):,} triangles"
            else:
                self.server.scene.add_mesh_simple(
                    "/surface", vertices.astype("float32"), faces.astype("uint32"), visible=False
                )
                said = "no surface: h does not cross this level here"
            self.gui_surface.content = f"Surface h = {level:.3f}: {said}"

    @property
    def url(self) -> str:
        host, port = self.server.get_host(), self.server.get_port()
        return f"http://[{host}]:{port}" if ":" in host else f"http://{host}:{port}"

    def close(self) -> None:
        self.server.stop()


def register(sub: argparse._SubParsersAction) -> None:
    """The ``casl.commands`` entry point: add ``view`` to the ``casl`` command line."""
    p = sub.add_parser("view", help="a 3-D model's h = level surface, runs and blame in a browser")
    p.add_argument("model", metavar="MODEL", help="a casl.model/v2 file of a 3-D h")
    p.add_argument("--dataset", metavar="D", help="its runs: drawn by label, with their blame")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1)")
    p.add_argument(
        "--port", type=port_number, default=8080, help="port (default 8080; 0: any free port)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check_bindable(args.host, args.port)
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    view = ModelView(args.model, args.dataset, host=args.host, port=args.port)
    try:
        print(f"casl view at {view.url}  (Ctrl-C stops it)", flush=True)
        while not stop.wait(0.5):
            pass
    finally:
        view.close()
        signal.signal(signal.SIGTERM, previous)
    return 0


__all__ = ["ModelView", "register", "run"]
