"""Shared machinery of the plugin registries (skills, node kinds, sim jobs): entry points are
loaded lazily, once, the first time a registry is asked for. Standard library only."""

from __future__ import annotations

import threading


class LoadsPluginsOnce:
    """Mixin for a registry with ``load_plugins()``: :meth:`ensure_plugins` runs it once.

    Thread-safe; a load that raised is tried again on the next call (so a fixed plugin is picked
    up without a restart). The registry's ``__init__`` must call :meth:`_init_plugin_state`.
    """

    _lock: threading.RLock
    _plugins_loaded: bool

    def _init_plugin_state(self) -> None:
        self._lock = threading.RLock()
        self._plugins_loaded = False

    def load_plugins(self) -> list[str]:  # pragma: no cover - every registry overrides it
        raise NotImplementedError

    def ensure_plugins(self) -> None:
        """Run :meth:`load_plugins` once."""
        with self._lock:
            if not self._plugins_loaded:
                self._plugins_loaded = True
                try:
                    self.load_plugins()
                except BaseException:
                    self._plugins_loaded = False
                    raise
