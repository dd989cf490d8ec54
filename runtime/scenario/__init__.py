"""Scenarios: the input schema, validation with the field named, built-in cases, overrides."""
from vsgen.runtime.scenario.scenario import *  # noqa: F403 (the package is the module's API)
from vsgen.runtime.scenario.scenario import __all__  # noqa: F401


def __getattr__(name: str):  # noqa: ANN202 (LAWS is looked up lazily: the laws import us)
    from vsgen.runtime.scenario import scenario as _module  # noqa: PLC0415
    return getattr(_module, name)
