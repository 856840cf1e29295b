"""Measures of an episode, from its columns: the fitness (:mod:`~ast_toolkit.measures.objectives`),
the behaviour descriptors (:mod:`~ast_toolkit.measures.behaviour`), the facts at a trip
(:mod:`~ast_toolkit.measures.facts`), its root cause (:mod:`~ast_toolkit.measures.attribution`) and
the mechanism that names it (:mod:`~ast_toolkit.measures.mechanism`).

The campaign computes them when an episode is flown and writes them into the run folder; the
analysis reads them back (or recomputes them from a trace). Pure numpy and the lane law: nothing
here loads the simulator or JSBSim.
"""
