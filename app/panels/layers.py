"""The *Layers* folder: show or hide each layer of the floor drawing."""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

from app.scene import LAYER_LABELS, LAYERS

if TYPE_CHECKING:
    from app.session import Session


class LayersPanel:
    def __init__(self, session: Session):
        self.session = session
        gui = session.gui
        self.folder: Any = gui.add_folder("Layers", order=6, expand_by_default=False)
        with self.folder:
            self.gui_layers = {layer: gui.add_checkbox(LAYER_LABELS[layer], True) for layer in LAYERS}
            self.gui_legend = gui.add_markdown(
                "Heat map: red h < 0 (unsafe), white h = 0, teal safe. Black line: h = 0. "
                "Blue lines: your levels (thick: too close for me). Runs: black failed, orange to "
                "blue by reward. Red dots: blamed failure samples; white: exonerated.")

    def wire(self) -> None:
        for layer, box in self.gui_layers.items():
            self.session.on_user(box, functools.partial(self._switched, layer))

    def _switched(self, layer: str, visible: object) -> None:
        self.session.scene.set_layer(layer, bool(visible))
