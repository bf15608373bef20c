"""Estimators registered by name, for ``replay``, ``balance`` and ``bench``, and the plugins that add them.

A *plugin* is an importable module that calls :func:`register` when it is imported. It gets
loaded in one of three ways, and its estimators then work in every command and in Monte Carlo
worker processes (``docs/extending.md``):

* an installed package declares it in the entry-point group :data:`ENTRY_POINT_GROUP`
  (``[project.entry-points."ranger_est.estimators"] my-plugin = "my_package.estimators"``); the
  registry imports every such module the first time it is asked for names, not at import;
* ``ranger-est --plugin MODULE`` on the command line;
* :func:`load_plugins` from Python (``plugins=`` of the Monte Carlo functions calls it).

An entry point that fails to import does not stop the estimators that work: it is reported by a
one-line :class:`~ranger_est.errors.PluginWarning` naming it, and asking for an estimator that is
not registered names the plugins that failed. A module given to :func:`load_plugins` (or
``--plugin``) that fails raises :class:`~ranger_est.errors.PluginError` naming it.

A worker process starts with the built-in estimators and the entry points only, so the modules
that registered the others travel with each task (:func:`worker_plugins`); an estimator
registered in ``__main__`` (a notebook, ``python -c``, an interactive session) cannot be
re-created there, and :func:`worker_plugins` says so and how to fix it.
"""

from __future__ import annotations

import importlib
import sys
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from importlib.metadata import entry_points

from ..errors import PluginError, PluginWarning
from .base import Estimator, EstimatorContext

#: Entry-point group through which an installed package adds estimators (value: a module).
ENTRY_POINT_GROUP = "ranger_est.estimators"

#: Module name of an interactive session, a notebook or ``python -c``: not importable elsewhere.
_MAIN = "__main__"


@dataclass(frozen=True)
class _Registration:
    factory: Callable[[EstimatorContext], Estimator]
    summary: str
    module: str  # the module that registered it: importing it again registers it again


_FACTORIES: dict[str, _Registration] = {}
_LOADED_PLUGINS: list[str] = []  # modules loaded by load_plugins, in order
_BROKEN: dict[str, str] = {}  # entry point name -> one-line reason
_ENTRY_POINTS_LOADED = False
_LOADING: list[str] = []  # the plugin modules being imported right now (innermost last)


def register(name: str, factory: Callable[[EstimatorContext], Estimator], summary: str) -> None:
    """Register ``factory(context) -> Estimator`` under ``name`` with a one-line summary.

    Call it at the top level of an importable module (a plugin): a worker process imports that
    module to re-create the estimator (see the module docs).

    Raises
    ------
    ValueError
        If ``name`` is already registered.
    """
    if name in _FACTORIES:
        raise ValueError(f"an estimator named {name!r} is already registered")
    module = _LOADING[-1] if _LOADING else sys._getframe(1).f_globals.get("__name__", _MAIN)
    _FACTORIES[name] = _Registration(factory, summary, module)


def available() -> dict[str, str]:
    """Registered estimator names and their summaries, sorted by name."""
    _load_builtin()
    return {name: reg.summary for name, reg in sorted(_FACTORIES.items())}


def create(name: str, context: EstimatorContext) -> Estimator:
    """Build the estimator registered as ``name``; an unknown name lists the known ones."""
    _load_builtin()
    try:
        registration = _FACTORIES[name]
    except KeyError:
        raise ValueError(f"unknown estimator {name!r}; {_known_text()}") from None
    return registration.factory(context)


def parse_names(text: str) -> list[str]:
    """Split a comma-separated list of estimator names and check each is registered."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError("no estimator named; give a comma-separated list such as legacy,ekf")
    known = available()
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"unknown estimator(s) {', '.join(unknown)}; {_known_text()}")
    return names


def load_plugins(modules: Iterable[str]) -> None:
    """Import each plugin module (which registers its estimators); a module already loaded is skipped.

    Raises
    ------
    PluginError
        Naming the first module that cannot be imported, and why.
    """
    _load_builtin()
    for module in modules:
        if module in _LOADED_PLUGINS:
            continue
        _import_plugin(module, f"cannot load the estimator plugin {module!r}")
        _LOADED_PLUGINS.append(module)


def plugins() -> tuple[str, ...]:
    """The plugin modules :func:`load_plugins` (or ``--plugin``) has loaded, in order."""
    return tuple(_LOADED_PLUGINS)


def worker_plugins(names: Iterable[str]) -> tuple[str, ...]:
    """The modules a fresh worker process imports so that the estimators ``names`` exist there.

    The built-in estimators and the entry points load by themselves; every other estimator needs
    the module that registered it.

    Raises
    ------
    ValueError
        If a name is not registered.
    PluginError
        If an estimator was registered in ``__main__`` (a notebook, ``python -c``, a script's
        top level), which no other process can import.
    """
    _load_builtin()
    modules: list[str] = []
    for name in names:
        if name not in _FACTORIES:
            raise ValueError(f"unknown estimator {name!r}; {_known_text()}")
        module = _FACTORIES[name].module
        if module == _MAIN:
            raise PluginError(
                f"the estimator {name!r} was registered in __main__ (a notebook, python -c or a "
                "script), so a worker process cannot re-create it: call ranger_est.fusion.register "
                "in an importable module and pass that module's name via plugins=[...] (or "
                "ranger-est --plugin MODULE), or run the trials in this process (workers=1)"
            )
        if not module.startswith("ranger_est.") and module not in modules:
            modules.append(module)
    return tuple(modules)


def _known_text() -> str:
    """``registered: a, b`` and, when some failed, the plugins that did not load."""
    text = "registered: " + (", ".join(sorted(_FACTORIES)) or "none")
    if _BROKEN:
        text += "; plugins that failed to load: " + ", ".join(sorted(_BROKEN))
    return text


def _import_plugin(module: str, what: str) -> None:
    """Import ``module`` with its registrations attributed to it; PluginError naming it on failure."""
    _LOADING.append(module)
    try:
        importlib.import_module(module)
    except Exception as exc:  # any error inside a plugin is the plugin's, reported in one line
        raise PluginError(f"{what}: {type(exc).__name__}: {exc}") from exc
    finally:
        _LOADING.pop()


def _load_entry_points() -> None:
    """Import every module of the :data:`ENTRY_POINT_GROUP` entry points, once."""
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        what = f"the estimator plugin {ep.name!r} ({ep.value}) of {ENTRY_POINT_GROUP} failed to load"
        try:
            if ep.attr:
                raise PluginError(f"{what}: its value must name a module, not the attribute {ep.attr!r}")
            _import_plugin(ep.module, what)
        except PluginError as exc:
            _BROKEN[ep.name] = str(exc)
            warnings.warn(str(exc), PluginWarning, stacklevel=4)


def _load_builtin() -> None:
    """Register the built-in estimators (each module registers on import), then the entry points."""
    from . import builtin  # noqa: F401

    _load_entry_points()
