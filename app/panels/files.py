"""The *Files* folder: download the dataset or model, upload a dataset, load example runs."""

from __future__ import annotations

import html
import json
from collections import Counter
from typing import TYPE_CHECKING, Any

import viser

from app.text import md
from app.viser_compat import hide_upload_toasts
from casl.core.errors import CaslError, InvalidConfig, InvalidFile
from casl.data.demonstrations import Dataset
from casl.simulation.examples import EXAMPLE_RUNS, example_dataset

if TYPE_CHECKING:
    from app.panels.tab import Tab

MAX_UPLOAD_BYTES = 20 * 2**20
EXAMPLES_LOADING = "Driving {n} example runs (scripted drivers, careful to crashing)…"
EXAMPLES_LOADED = "Loaded {n} example runs in {world}."


class FilesPanel:
    def __init__(self, session: Tab):
        self.session = session
        gui = session.gui
        self.folder: Any = gui.add_folder("Files", order=8, expand_by_default=False)
        with self.folder:
            self.gui_download_data = gui.add_button("Download dataset", icon=viser.Icon.DOWNLOAD)
            self.gui_download_model = gui.add_button("Download model", icon=viser.Icon.DOWNLOAD)
            self.gui_upload = gui.add_upload_button(
                "Upload dataset", icon=viser.Icon.UPLOAD, mime_type="application/json"
            )
            self.gui_upload_status = gui.add_html("")
            self.gui_examples = gui.add_button("Load example runs", icon=viser.Icon.WAND)
            # what became of the press: the runs take seconds to drive and store on a busy
            # machine, and a button that only greys out for that long reads as a lost click
            self.gui_examples_status = gui.add_markdown("")

    def handles(self) -> list[Any]:
        return [self.folder]

    def wire(self) -> None:
        on = self.session.on_user
        on(self.gui_download_data, lambda _: self.download_dataset(), kind="on_click")
        on(self.gui_download_model, lambda _: self.download_model(), kind="on_click")
        on(self.gui_upload, self.upload_dataset, kind="on_upload")
        on(self.gui_examples, lambda _: self.load_examples(), kind="on_click")

    def download_dataset(self) -> None:
        s = self.session
        assert s.hub is not None and s.world is not None
        dataset = s.hub.store.export_dataset(world=s.world.name)
        if not dataset.demonstrations:
            s.notify("Nothing to download", "This world has no runs yet.", error=True)
            return
        body = json.dumps(dataset.to_json_dict()).encode()
        s.client.send_file_download(self._filename("dataset"), body, save_immediately=True)

    def download_model(self) -> None:
        s = self.session
        assert s.hub is not None and s.world is not None
        product = s.hub.view(s.world.name).product
        if product is None:
            s.notify(
                "No model yet",
                "Record a run first; the model appears when it is fitted.",
                error=True,
            )
            return
        body = json.dumps(product.model.to_json_dict(), indent=1).encode()
        s.client.send_file_download(self._filename("model"), body, save_immediately=True)

    def _filename(self, kind: str) -> str:
        s = self.session
        assert s.hub is not None and s.world is not None
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in s.hub.name)
        return f"casl-{safe}-{s.world.name}.{kind}.json"

    def upload_dataset(self, uploaded: Any) -> None:
        s = self.session
        assert s.hub is not None and s.world is not None
        hide_upload_toasts(s.client)  # the verdict below and the notice replace it
        name = str(getattr(uploaded, "name", "upload"))[:200]
        content = getattr(uploaded, "content", b"")
        try:
            if len(content) > MAX_UPLOAD_BYTES:
                raise InvalidFile(
                    f"the file has {len(content) / 2**20:.0f} MB; the limit is "
                    f"{MAX_UPLOAD_BYTES / 2**20:.0f} MB"
                )
            try:
                data = json.loads(content.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise InvalidFile(f"not a JSON file ({exc})") from None
            dataset = Dataset.from_json_dict(data)
            s.hub.import_dataset(s.world, dataset, source=name)
        except CaslError as exc:
            # viser's own "File uploaded successfully." toast is closed (hide_upload_toasts):
            # it only says the bytes arrived. Our verdict is a red notification and a red line.
            s.notify(f"Upload refused: nothing imported from {name}", str(exc), error=True)
            self._upload_verdict(False, f"Upload refused: nothing imported from {name}. {exc}")
            return
        where = _other_worlds(dataset, s.world.name)
        s.notify("Dataset imported", f"{len(dataset.demonstrations)} runs from {name}{where}.")
        self._upload_verdict(
            True, f"Imported {len(dataset.demonstrations)} runs from {name}{where}."
        )

    def _upload_verdict(self, ok: bool, text: str) -> None:
        color, mark = ("#1b6e3a", "✔") if ok else ("#b3261e", "✖")
        self.gui_upload_status.content = (
            f'<div style="font-size:0.85em;font-weight:600;color:{color};border-left:4px solid '
            f'{color};padding:2px 6px">{mark} {html.escape(text)}</div>'
        )

    def load_examples(self) -> None:
        s = self.session
        assert s.hub is not None and s.world is not None
        world = s.world
        self.gui_examples.disabled = True
        self.gui_examples_status.content = EXAMPLES_LOADING.format(n=EXAMPLE_RUNS)
        try:
            if s.hub.store.runs(world.name):
                raise InvalidConfig(
                    "example runs only fill a world with no runs; this one has some"
                )
            dataset = example_dataset(world, s.config, n_runs=EXAMPLE_RUNS)
            n = s.hub.load_examples(world, dataset)
        except CaslError as exc:
            self.gui_examples_status.content = f"No example runs loaded: {md(exc)}"
            s.notify("No example runs loaded", str(exc), error=True)
            return
        finally:
            self.gui_examples.disabled = False
        self.gui_examples_status.content = EXAMPLES_LOADED.format(n=n, world=md(world.name))
        s.notify("Example runs loaded", f"{n} runs of scripted drivers (careful to crashing).")


def _other_worlds(dataset: Dataset, shown: str) -> str:
    """`` (6 of them for world 'cluttered', 2 for 'corridor')`` for the runs of an import that
    belong to worlds other than the one shown (as :meth:`ProfileHub.import_dataset` places them),
    else ``""``."""
    default = str((dataset.model_extra or {}).get("world") or shown)
    counts = Counter(
        str((d.model_extra or {}).get("world") or default) for d in dataset.demonstrations
    )
    others = [(w, k) for w, k in sorted(counts.items()) if w != shown]
    if not others:
        return ""
    (first, k), rest = others[0], others[1:]
    parts = [f"{k} of them for world {first!r}", *(f"{j} for {w!r}" for w, j in rest)]
    return f" ({', '.join(parts)}; pick the world to see them)"
