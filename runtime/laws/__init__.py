"""Control laws: one class per law (:mod:`.base` is the interface), registered by name
(:mod:`.registry`)."""
from vsgen.runtime.laws.registry import get, names, register

__all__ = ["get", "names", "register"]
