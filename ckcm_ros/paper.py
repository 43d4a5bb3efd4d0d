"""``python -m ckcm_ros.paper --out DIR``: the same as the ``ckcm_paper`` command (ckcm_ros.tools.paper)."""

from ckcm_ros.tools.paper import main

if __name__ == "__main__":
    raise SystemExit(main())
