"""Experiments over many campaigns, each writing its tables with the command that recreates them.

- :mod:`~ast_toolkit.experiments.runner`: one campaign per (attacker, seed), flown or resumed in
  its run folder, with one budget type; every experiment below that flies campaigns uses it.
- :mod:`~ast_toolkit.experiments.compare`: every attacker over seeds at one budget (``compare``).
- :mod:`~ast_toolkit.experiments.manifest`, :mod:`~ast_toolkit.experiments.mutants`: the mutation
  benchmark's manifest and its mutation score (``bench mutants``).
- :mod:`~ast_toolkit.experiments.mechanisms`: the named failure mechanisms each attacker finds
  (``bench mechanisms``).
- :mod:`~ast_toolkit.experiments.throughput`: the cost of the simulator, the workers, Ray, traces
  and requirements (``bench sim``, ``workers``, ``ray``, ``trace``, ``stl``).
- :mod:`~ast_toolkit.experiments.tables`: the cells of their CSV and Markdown tables.
"""
