"""Whether a server can listen on ``host:port`` now: checked before viser starts (by ``casl
serve`` and :class:`app.server.CaslApp`), since viser, given an address it cannot bind, retries
on the next port forever and never reports."""

from __future__ import annotations

import errno
import socket

from casl.core.errors import InvalidConfig


def check_bindable(host: str, port: int) -> None:
    """Raise :class:`casl.InvalidConfig` unless a server can listen on ``host:port`` now
    (resolving and binding a throwaway socket takes microseconds)."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as exc:
        reason = exc.strerror if isinstance(exc, socket.gaierror) else str(exc)
        raise InvalidConfig(f"--host {host!r}: cannot resolve it ({reason})") from None
    family, kind, proto, _, address = infos[0]
    with socket.socket(family, kind, proto) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server's own socket
        try:
            sock.bind(address)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise InvalidConfig(
                    f"--port {port}: already in use on {host}; stop what listens there, or pick "
                    "another port (--port 0: any free port)"
                ) from None
            if exc.errno == errno.EADDRNOTAVAIL:
                raise InvalidConfig(
                    f"--host {host!r}: not an address of this machine (127.0.0.1 serves this "
                    "machine only, 0.0.0.0 every interface)"
                ) from None
            if exc.errno == errno.EACCES:
                raise InvalidConfig(
                    f"--port {port}: permission denied (ports below 1024 need privileges)"
                ) from None
            raise InvalidConfig(f"cannot listen on {host}:{port}: {exc.strerror}") from None


__all__ = ["check_bindable"]
