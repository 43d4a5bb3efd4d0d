"""``python -m ckcm_ros.tools.analysis BAG``: the same as ``ckcm_analyze BAG``."""

import sys

from .cli import main

sys.exit(main())
