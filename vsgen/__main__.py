"""``python -m vsgen``: the same as the ``vsgen`` command."""
import sys

from vsgen.cli import main

sys.exit(main())
