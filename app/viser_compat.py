"""The one place the app touches viser's private API, with the version range it was checked on.

viser has no public way to refuse a share tunnel (only to hide its button), exports the hotkey
type only from its private ``_messages`` module, has no switch for the upload button's own
"File uploaded successfully." toast, and no cheap way to move a node 25 times a second
(:func:`move_node`), nor to wake its event loop once for many clients (:func:`one_wake`).
All five are here and nowhere else in ``app/``,
so a viser upgrade that moves them breaks this module, loudly and at import, instead of the panels.

Checked on viser 1.1.0 and 1.1.1: ``HotkeyKey`` and ``ShareUrlRequest`` live in
``viser._messages``; the server keeps its websocket server in ``ViserServer._websock_server``,
whose ``unregister_handler`` / ``_incoming_handlers`` hold the message handlers. The floor is
1.1.0: ``gui.add_command`` and ``HotkeyKey`` came in 1.0.27, but before 1.1.0 ``get_port()``
answered 0 for a server started on port 0 (any free port).
"""

from __future__ import annotations

import contextlib
import logging
import re
from collections.abc import Iterator, Sequence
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


def move_node(
    node: viser.SceneNodeHandle,
    position: tuple[float, float, float],
    wxyz: tuple[float, float, float, float],
) -> None:
    """Set a scene node's pose as its ``position`` and ``wxyz`` setters do, without their
    checks: the setters cast both, compare them with ``np.allclose`` and build the messages
    through closures, 125 us a pose, where the two messages alone take 25 us (the 50 Hz tick
    moves every driving tab's chair 25 times a second; :meth:`app.scene.SceneView.set_pose`
    sends only changed poses itself). Checked on viser 1.1.1: ``node._impl`` holds ``name``,
    ``position``, ``wxyz`` (arrays) and ``api._queue_scene_message``. Falls back to the setters."""
    try:
        impl = node._impl
        queue = impl.api._queue_scene_message
        impl.position[:] = position
        impl.wxyz[:] = wxyz
    except AttributeError:
        node.position = position
        node.wxyz = wxyz
        return
    queue(_messages.SetPositionMessage(impl.name, position))
    queue(_messages.SetOrientationMessage(impl.name, wxyz))


_BUFFER_PARTS = ("atomic_start", "buffer_lock", "atomic_counter", "message_event", "event_loop")


@contextlib.contextmanager
def one_wake(clients: Sequence[viser.ClientHandle]) -> Iterator[bool]:
    """Hold what the block queues for ``clients`` and wake viser's event loop once at its end.

    Outside an atomic block every message a thread queues wakes the event loop
    (``call_soon_threadsafe``: a write to its self-pipe, which lets go of the GIL; with other
    threads busy, getting it back took 0.4 ms on average on 2 cores), and so does the end of
    each ``client.atomic()``. The tick draws 32 tabs; that was 20 wakes a tick. Inside this
    block each client's buffer counts as in an atomic block (``atomic_start``); at its end the
    counts go back and one callback on the loop sets every buffer's ``message_event``, what
    ``atomic_end`` does one client at a time. Checked on viser 1.1.1:
    ``client._websock_connection.get_message_buffer()`` is an ``AsyncMessageBuffer`` with
    ``atomic_start``, ``buffer_lock``, ``atomic_counter``, ``message_event``, ``event_loop``.
    Without them, the block runs as it is. Yields whether it holds the messages."""
    try:
        buffers = [c._websock_connection.get_message_buffer() for c in clients]
    except AttributeError:
        buffers = []
    if not all(all(hasattr(b, a) for a in _BUFFER_PARTS) for b in buffers):
        buffers = []
    loops = {id(b.event_loop): b.event_loop for b in buffers}
    held = []
    try:
        for b in buffers:
            b.atomic_start()
            held.append(b)
        yield bool(held) and len(held) == len(clients)
    finally:
        for b in held:
            with b.buffer_lock:
                b.atomic_counter -= 1
        for loop in loops.values():
            mine = [b for b in held if b.event_loop is loop]
            try:
                loop.call_soon_threadsafe(_wake, mine)
            except RuntimeError:  # the loop is closed (the server stopped): nothing to wake
                pass


def _wake(buffers: list) -> None:  # type: ignore[type-arg]
    """On viser's event loop: tell each buffer's sender that messages are waiting."""
    for b in buffers:
        if b.atomic_counter == 0:
            b.message_event.set()


__all__ = [
    "UPLOAD_TOAST",
    "VISER_MIN",
    "VISER_VERSION",
    "HotkeyKey",
    "hide_upload_toasts",
    "move_node",
    "one_wake",
    "refuse_share_tunnel",
    "share_tunnel_refused",
]
