"""``ckcm_paper``: section 4 of Nguyen & Pooran (1989) redone with `ckcm_ros.model`.

The computation is in `study`, the published numbers in `data`, the text in `report`, the figures
in `plots`; `cli` is the command.
"""
