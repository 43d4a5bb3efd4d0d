"""``ckcm_analyze``: the offline report of a recorded run.

`data` loads a bag into time series per arm, `metrics` computes the figures of merit, `plots`
draws them and `cli` writes the report (the command and :func:`cli.analyze_bag`, which the demo
calls).
"""
