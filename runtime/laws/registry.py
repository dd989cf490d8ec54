"""The control laws by name: ``controller.law`` in a scenario and ``--controller`` on the
command line are checked against :func:`names`. A law registers itself with :func:`register`
and its module is listed in :data:`BUILTIN_MODULES`."""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, TypeVar

if TYPE_CHECKING:
    from vsgen.runtime.laws.base import Controller

__all__ = ["register", "names", "get", "BUILTIN_MODULES", "DEFAULT_LAW"]

# imported on first use (the laws import the scenario package, which validates against us)
BUILTIN_MODULES = ("vsgen.runtime.laws.adaptive", "vsgen.runtime.laws.ibvs",
                   "vsgen.runtime.laws.transpose_frozen", "vsgen.runtime.laws.dls")

DEFAULT_LAW = "adaptive"   # controller.law when a scenario gives none

_LAWS: dict[str, type[Controller]] = {}
_loaded = False
C = TypeVar("C", bound="type[Controller]")


def register(cls: C) -> C:
    """Class decorator: make ``cls`` available as ``cls.name``."""
    name = cls.name
    if name in _LAWS and _LAWS[name] is not cls:
        raise ValueError(f"control law {name!r} registered twice")
    _LAWS[name] = cls
    return cls


def _load() -> None:
    global _loaded
    if not _loaded:
        _loaded = True
        for mod in BUILTIN_MODULES:
            importlib.import_module(mod)


def names() -> tuple[str, ...]:
    """Every registered law, in alphabetical order."""
    _load()
    return tuple(sorted(_LAWS))


def get(name: str) -> type[Controller]:
    """The class of law ``name`` (KeyError if unknown: callers validate with :func:`names`)."""
    _load()
    return _LAWS[name]
