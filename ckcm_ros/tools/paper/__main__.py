"""``python -m ckcm_ros.tools.paper --out DIR``: the same as ``ckcm_paper --out DIR``."""

import sys

from .cli import main

sys.exit(main())
