"""``python -m components.build``: the command line of :mod:`components.build.cli`."""
import sys

from .cli import main

sys.exit(main())
