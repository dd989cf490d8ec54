"""Scenarios: the input schema, validation with the field named, built-in cases, overrides."""
from vsgen.runtime.scenario.scenario import *  # noqa: F403 (the package is the module's API)
from vsgen.runtime.scenario.scenario import __all__  # noqa: F401
