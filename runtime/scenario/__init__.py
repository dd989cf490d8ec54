"""Scenarios: the input schema, validation with the field named, built-in cases, overrides."""
from vsgen.runtime.scenario.overrides import replace, with_overrides
from vsgen.runtime.scenario.scenario import *  # noqa: F403 (the package is the module's API)
from vsgen.runtime.scenario.scenario import __all__ as _scenario_all
from vsgen.runtime.scenario.sources import builtin_descriptions, builtin_toml, from_dict, load

__all__ = [*_scenario_all, "load", "from_dict", "builtin_toml", "builtin_descriptions",
           "with_overrides", "replace"]


def __getattr__(name: str):  # LAWS is looked up lazily: the laws import this package
    from vsgen.runtime.scenario import scenario as _module
    return getattr(_module, name)
