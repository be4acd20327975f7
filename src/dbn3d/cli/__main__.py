"""``python -m dbn3d.cli``: the ``dbn3d`` command."""

import sys

from . import main

sys.exit(main())
