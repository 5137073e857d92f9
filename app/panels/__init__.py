"""The GUI panels of one tab, one module each, owned by :class:`app.session.Session`.

A panel builds its controls in ``client.gui`` (handles named ``gui_*``), wires their callbacks
through :meth:`app.session.Session.on_user`, and shows what the session tells it. The state the
tick reads (mode, simulator, filter) stays on the session.
"""
