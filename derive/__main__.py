"""``python -m vsgen.derive``: the same as ``vsgen derive``."""
import sys

from .cli import derive_main

sys.exit(derive_main(sys.argv[1:]))
