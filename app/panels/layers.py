"""The *Layers* folder: show or hide each layer. The one legend lies on the floor, below it, and
always in view (:meth:`app.scene.SceneView.draw_legend`); this folder points to it."""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

from app.scene import LAYER_LABELS, LAYERS
from app.tabstate import Mode
from app.verifying import VerifyDrawing, VerifyService

if TYPE_CHECKING:
    from app.fitting import FitProduct
    from app.panels.tab import Tab


LEGEND = (
    '<div style="font-size:0.78em;line-height:1.4">The legend of everything the floor can show '
    "lies on the floor, below it.</div>"
)
VERIFY_EMPTY = "**Verify:** no model yet"
VERIFY_OFF = "**Verify:** turn the layer on to check the model shown (it takes a while)"


class LayersPanel:
    def __init__(self, session: Tab):
        self.session = session
        gui = session.gui
        self.folder: Any = gui.add_folder("Layers", order=6, expand_by_default=False)
        with self.folder:
            self.gui_layers = {
                layer: gui.add_checkbox(LAYER_LABELS[layer], session.scene.visible[layer])
                for layer in LAYERS
            }
            self.gui_legend = gui.add_html(LEGEND)
            self.gui_verify = gui.add_markdown(VERIFY_EMPTY)
        self._service: VerifyService | None = None
        self._product: FitProduct | None = None
        self._verified: FitProduct | None = None  # the model the layer shows

    def handles(self) -> list[Any]:
        return [self.folder]

    def wire(self) -> None:
        for layer, box in self.gui_layers.items():
            self.session.on_user(box, functools.partial(self._switched, layer))

    def verify(self, service: VerifyService, product: FitProduct | None) -> None:
        """The model now shown: while the *Verify* layer is on, verify it in the background and
        draw the layer when done, if the tab still shows it (a newer model's verification follows
        it). While the layer is off nothing runs: turning it on verifies the model shown then."""
        self._service, self._product = service, product
        tab = self.session
        scene, hub, world = tab.scene, tab.hub, tab.world
        if product is None or world is None or hub is None:
            self._clear(VERIFY_EMPTY)
            return
        if self._verified is product:
            return
        if not scene.visible["verify"]:
            self._clear(VERIFY_OFF)
            return
        self.gui_verify.content = "**Verify:** checking this model..."

        def done(drawing: VerifyDrawing | None, error: str | None) -> None:
            if tab.state.is_(Mode.CLOSED) or tab.world is not world:
                return
            if hub.view(world.name).product is not product:
                return
            if drawing is None:  # keep the last good layer
                self.gui_verify.content = f"**Verify:** could not verify this model: {error}"
                return
            self._verified = product
            scene.draw_verify(drawing)
            summary = drawing.summary.replace("\n", "; ")
            self.gui_verify.content = f"**Verify** ({drawing.seconds:.0f} s): {summary}"

        service.submit(id(self), product.model, world, done)

    def _clear(self, message: str) -> None:
        self.session.scene.draw_verify(None)
        self._verified = None
        self.gui_verify.content = message

    def _switched(self, layer: str, visible: object) -> None:
        self.session.scene.set_layer(layer, bool(visible))
        if layer == "verify" and visible and self._service is not None:
            self.verify(self._service, self._product)
