"""Package discovery: each top-level layer folder is installed as a subpackage of ``vsgen``
(``derive/`` -> ``vsgen.derive``, ...), every subpackage found by setuptools, none listed by hand."""
from setuptools import find_namespace_packages, setup

LAYERS = ("derive", "generated", "runtime", "studies")
found = find_namespace_packages(include=[f"{layer}" for layer in LAYERS]
                                + [f"{layer}.*" for layer in LAYERS],
                                exclude=["*.__pycache__", "*.__pycache__.*"])
setup(
    packages=["vsgen"] + [f"vsgen.{name}" for name in found],
    package_dir={"vsgen": "vsgen", **{f"vsgen.{layer}": layer for layer in LAYERS}},
)
