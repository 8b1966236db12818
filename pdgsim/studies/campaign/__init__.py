"""Monte Carlo campaigns (DESIGN.md "pdgsim campaign"): grid, plans, tasks, executors, results.

A campaign flies run i = 0..R-1 of every controller × plant × sweep point. The pieces:
``settings`` (the ``[campaign]`` table), ``sweep`` (``--sweep`` parsing and the grid),
``plans`` (one plan per distinct planning scenario, cached by hash), ``tasks`` (one run: what a
worker executes), ``executors`` (serial, process pool, Dask), ``results`` (``results.csv``,
resume check), ``summary`` (success table with Wilson intervals, Table 4.3), ``figures`` and
``engine`` (the whole campaign).
"""
