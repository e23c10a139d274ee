"""Keep compiled libraries loaded across CQ-editor's module reloading.

CQ-editor (0.7, preference "Reload imported modules", on by default) deletes from ``sys.modules``
every module a script imported during a render, so that edited helper modules are re-read at the
next F5. That is harmless for pure-Python code but fatal for many compiled extensions: NumPy 2
refuses to initialise its extension modules twice in one process, so the second render of any
script whose first render loaded ``numpy.fft`` (SciPy does) fails with
``ImportError: cannot load module more than once per process``; Cython and pybind11 modules
(SciPy, pandas, pyarrow, matplotlib) have the same kind of restriction.

:class:`ModuleKeeper` is an import hook (an entry of ``sys.meta_path``, which CQ-editor leaves
alone) that remembers the installed libraries a render loaded -- every module whose top-level
package lives in the standard library or a ``site-packages`` folder, never ``freeseg_cad``,
``cq_editor_plugin`` or the user's own modules -- and, when a later render imports one of them
again after CQ-editor dropped it, hands back the module object already loaded instead of running
its initialisation a second time. The user's own files (next to the script) and ``freeseg_cad``
are reloaded as CQ-editor intends.

The keeper is installed once per process by :func:`install` (``cq_editor_plugin`` calls it on
import when CQ-editor is running); a second install, also from a re-imported copy of this module,
finds the first keeper by its marker attribute and reuses it.
"""

from __future__ import annotations

import importlib.machinery
import os
import site
import sys
import sysconfig

__all__ = ["ModuleKeeper", "install", "installed_keeper", "NEVER_KEPT"]

#: Marker attribute of the keeper object in ``sys.meta_path`` (its value: the keeper's version).
MARKER = "_freeseg_cad_module_keeper"
_VERSION = 1

#: Top-level packages that are always reloaded (ours, and CQ-editor's script module).
NEVER_KEPT = frozenset({"freeseg_cad", "cq_editor_plugin", "__main__", "__cq_main__"})


def _library_dirs() -> tuple[str, ...]:
    """Real paths of the standard library and the site-packages folders (with a trailing sep)."""
    dirs = set()
    for key in ("stdlib", "platstdlib", "purelib", "platlib"):
        p = sysconfig.get_paths().get(key)
        if p:
            dirs.add(p)
    try:
        dirs.update(site.getsitepackages())
    except AttributeError:  # some virtualenv versions
        pass
    try:
        dirs.add(site.getusersitepackages())
    except AttributeError:
        pass
    return tuple(sorted({os.path.join(os.path.realpath(d), "") for d in dirs if d}))


class _KeptLoader:
    """Loader that returns a module object loaded before (no initialisation runs again)."""

    def __init__(self, module, original_spec):
        self.module = module
        self.original_spec = original_spec

    def create_module(self, spec):
        return self.module

    def exec_module(self, module) -> None:
        # importlib has set module.__spec__ to our spec; give the module its own back
        if self.original_spec is not None:
            try:
                module.__spec__ = self.original_spec
            except AttributeError:
                pass


class ModuleKeeper:
    """A ``sys.meta_path`` finder that re-serves library modules dropped from ``sys.modules``.

    It finds nothing new: for a name it has not kept it returns None and the regular finders
    load the module; it notes the name and keeps the module once its import has completed.
    """

    def __init__(self) -> None:
        setattr(self, MARKER, _VERSION)
        self.kept: dict[str, object] = {}
        self.pending: list[str] = []
        self.served = 0
        self._dirs = _library_dirs()
        self._top_ok: dict[str, bool] = {}

    # -- deciding what to keep ------------------------------------------------------------------
    def _is_library(self, top: str) -> bool:
        ok = self._top_ok.get(top)
        if ok is None:
            if top not in sys.modules:
                return False  # decided once the package is loaded
            ok = self._top_ok[top] = self._locate(top)
        return ok

    def _locate(self, top: str) -> bool:
        if top in NEVER_KEPT:
            return False
        mod = sys.modules.get(top)
        spec = getattr(mod, "__spec__", None)
        if mod is None or spec is None:
            return False
        origin = spec.origin
        if origin in ("built-in", "frozen"):
            return True
        places = [origin] if origin and os.path.isabs(origin) else list(spec.submodule_search_locations or [])
        if not places:
            return False
        return all(os.path.realpath(p).startswith(self._dirs) for p in places)

    def _keep(self, name: str) -> bool:
        """Keep ``sys.modules[name]`` if it is a library module whose import has completed."""
        mod = sys.modules.get(name)
        if mod is None:
            return True  # failed or not there: nothing to keep, forget the name
        spec = getattr(mod, "__spec__", None)
        if spec is not None and getattr(spec, "_initializing", False):
            return False  # still running its initialisation: look again later
        if self._is_library(name.partition(".")[0]):
            self.kept[name] = mod
        return True

    def collect(self, names=None) -> int:
        """Keep the completed library modules among ``names`` (default: all of ``sys.modules``).

        Returns
        -------
        int
            How many modules are kept in all.
        """
        for name in list(sys.modules if names is None else names):
            self._keep(name)
        return len(self.kept)

    # -- the finder protocol --------------------------------------------------------------------
    def find_spec(self, name, path=None, target=None):
        if self.pending:
            pending, self.pending = self.pending, []
            self.pending = [n for n in pending if not self._keep(n)]
        mod = self.kept.get(name)
        if mod is None or name in sys.modules:
            self.pending.append(name)
            return None
        original = getattr(mod, "__spec__", None)
        self.served += 1
        return importlib.machinery.ModuleSpec(
            name,
            _KeptLoader(mod, original),
            origin=getattr(original, "origin", None),
            is_package=hasattr(mod, "__path__"),
        )

    def invalidate_caches(self) -> None:
        """Part of the finder protocol (``importlib.invalidate_caches``); nothing is cached here."""


def installed_keeper() -> ModuleKeeper | None:
    """The keeper in ``sys.meta_path`` (from any copy of this module), or None."""
    for finder in sys.meta_path:
        if getattr(finder, MARKER, None) is not None:
            return finder
    return None


def install() -> ModuleKeeper:
    """Put a :class:`ModuleKeeper` first in ``sys.meta_path`` (once per process) and return it.

    The modules loaded so far are kept at once; later ones as they are imported.
    """
    keeper = installed_keeper()
    if keeper is None:
        keeper = ModuleKeeper()
        sys.meta_path.insert(0, keeper)
    keeper.collect()
    return keeper
