"""The GUI panels of one tab, one module each.

A panel builds its controls in ``client.gui`` (handles named ``gui_*``), wires their callbacks
through :meth:`app.panels.tab.Tab.on_user`, and shows what it is told. It sees its tab only
through :class:`app.panels.tab.Tab` (no import of :mod:`app.session`), and the tab's state only
through :class:`app.tabstate.TabState`'s public methods.
"""
