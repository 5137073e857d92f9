"""The one place the app touches viser's private API, with the version range it was checked on.

viser has no public way to refuse a share tunnel (only to hide its button), exports the hotkey
type only from its private ``_messages`` module, and has no switch for the upload button's own
"File uploaded successfully." toast. All three are here and nowhere else in ``app/``,
so a viser upgrade that moves them breaks this module, loudly and at import, instead of the panels.

Checked on viser 1.1.0 and 1.1.1: ``HotkeyKey`` and ``ShareUrlRequest`` live in
``viser._messages``; the server keeps its websocket server in ``ViserServer._websock_server``,
whose ``unregister_handler`` / ``_incoming_handlers`` hold the message handlers. The floor is
1.1.0: ``gui.add_command`` and ``HotkeyKey`` came in 1.0.27, but before 1.1.0 ``get_port()``
answered 0 for a server started on port 0 (any free port).
"""

from __future__ import annotations

import logging
import re
from importlib.metadata import version

import viser
from viser import _messages

log = logging.getLogger(__name__)

VISER_MIN = (1, 1, 0)  # get_port() reports the bound port of port=0 from 1.1.0 on
VISER_BELOW = (2, 0, 0)


def _parse(text: str) -> tuple[int, int, int]:
    major, minor, patch = ([int(n) for n in re.findall(r"\d+", text)[:3]] + [0, 0, 0])[:3]
    return major, minor, patch


VISER_VERSION = _parse(version("viser"))
if not VISER_MIN <= VISER_VERSION < VISER_BELOW:
    raise ImportError(
        f"the CASL app needs viser >= {'.'.join(map(str, VISER_MIN))} and < 2, found "
        f"{version('viser')}: python3 -m pip install 'viser>=1.1,<2'"
    )

HotkeyKey = _messages.HotkeyKey  # the keys gui.add_command(hotkey=...) accepts


def refuse_share_tunnel(server: viser.ViserServer) -> bool:
    """Drop the server's handler of share-URL requests, so no client can open a public tunnel
    (``configure_theme(show_share_button=False)`` only hides the button). True when it worked."""
    try:
        server._websock_server.unregister_handler(_messages.ShareUrlRequest)
    except (AttributeError, AssertionError, KeyError, ValueError):
        log.warning("could not remove viser's share-URL handler; the share button is only hidden")
        return False
    return True


def share_tunnel_refused(server: viser.ViserServer) -> bool:
    """Whether the server has no handler left for share-URL requests (for the tests)."""
    handlers = getattr(server._websock_server, "_incoming_handlers", None)
    return handlers is not None and _messages.ShareUrlRequest not in handlers


UPLOAD_TOAST = "File uploaded successfully."
_CLOSE_UPLOAD_TOASTS = """(() => {
  const close = () => {
    for (const el of document.querySelectorAll('[role="alert"]')) {
      if (!el.textContent.includes(%s) || el.dataset.caslClosed) continue;
      el.dataset.caslClosed = "1";
      el.style.display = "none";
      const button = el.querySelector("button");
      if (button) button.click();
    }
  };
  close();
  const watch = new MutationObserver(close);
  watch.observe(document.body, {childList: true, subtree: true});
  setTimeout(() => watch.disconnect(), 3000);
})();"""


def hide_upload_toasts(client: viser.ClientHandle) -> bool:
    """Close viser's own upload toast in this tab (shown, or shown within 3 s): it only says the
    bytes arrived, and beside a refusal it contradicts it; the app's own notice says what became
    of the file. Call it when an upload arrives (the toast shows as the last bytes go out). Checked on viser 1.1.1 (the toast is a Mantine notification, ``role="alert"``, sent by
    the client itself; ``RunJavascriptMessage`` runs a script in the tab). True when sent."""
    import json

    try:
        client._websock_connection.queue_message(
            _messages.RunJavascriptMessage(source=_CLOSE_UPLOAD_TOASTS % json.dumps(UPLOAD_TOAST))
        )
    except AttributeError:
        log.warning("could not hide viser's upload toast; it shows beside the app's verdict")
        return False
    return True


__all__ = [
    "UPLOAD_TOAST",
    "VISER_MIN",
    "VISER_VERSION",
    "HotkeyKey",
    "hide_upload_toasts",
    "refuse_share_tunnel",
    "share_tunnel_refused",
]
