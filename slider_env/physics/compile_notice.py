"""One line on stderr when this package's numba kernels compile (instead of a silent pause).

The kernels are compiled with ``cache=True``: the first use after an install (or after an edit of
a kernel, or with an empty ``NUMBA_CACHE_DIR``) compiles them, ~20 s on an idle machine and
minutes on a loaded one; every later process loads them from numba's on-disk cache in about a
second. ``install()`` (called when ``slider_env.physics`` is imported) registers a listener for
numba's ``"numba:compile"`` event, which numba broadcasts only when a dispatcher really
compiles, never when it loads a cached compilation: the first compilation of a kernel of
``slider_env`` in a process writes ``NOTICE`` to stderr, once per process; a cached run writes
nothing. ``SLIDER_CHAIN_COMPILE_NOTICE=0`` turns the line off. ``slider-chain warm`` compiles
every kernel ahead (one step of each registered env id and of the vector env).
"""

from __future__ import annotations

import os
import sys
import threading

#: The line written when the kernels start compiling ({where}: numba's cache directory).
NOTICE = ("slider-chain: compiling the numba kernels (once after an install: ~20 s on an idle machine, "
          "minutes on a loaded one; cached in {where}; 'slider-chain warm' compiles them ahead)")

_STATE = {"installed": False, "shown": False}
_LOCK = threading.Lock()


def _ours(dispatcher) -> bool:
    module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
    return module == "slider_env" or module.startswith("slider_env.")


def _where(dispatcher) -> str:
    """``NUMBA_CACHE_DIR`` when set, else where numba caches this kernel (its module's __pycache__)."""
    root = os.environ.get("NUMBA_CACHE_DIR")
    if root:
        return root
    path = getattr(getattr(dispatcher, "_cache", None), "cache_path", None)
    return str(path) if path else "numba's cache"


def _show(dispatcher) -> None:
    with _LOCK:
        if _STATE["shown"]:
            return
        _STATE["shown"] = True
    if os.environ.get("SLIDER_CHAIN_COMPILE_NOTICE", "1").strip().lower() in ("0", "no", "off", "false"):
        return
    try:
        sys.stderr.write(NOTICE.format(where=_where(dispatcher)) + "\n")
        sys.stderr.flush()
    except (OSError, ValueError, AttributeError):  # no usable stderr: nothing to tell
        pass


def install() -> bool:
    """Register the listener (once per process); False if this numba has no event API."""
    with _LOCK:
        if _STATE["installed"]:
            return True
        try:
            from numba.core import event
        except ImportError:  # pragma: no cover - numba < 0.53 (the project needs >= 0.59)
            return False

        class _CompileListener(event.Listener):
            def on_start(self, ev):
                data = ev.data if isinstance(ev.data, dict) else {}
                if _ours(data.get("dispatcher")):
                    _show(data.get("dispatcher"))

            def on_end(self, ev):
                pass

        event.register("numba:compile", _CompileListener())
        _STATE["installed"] = True
        return True


def shown() -> bool:
    """Whether this process has compiled (and announced) a kernel."""
    return _STATE["shown"]
