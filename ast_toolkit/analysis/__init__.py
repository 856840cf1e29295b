"""Analysis of run folders: the failure report of ``ast-toolkit report``.

Reads run folders only (``run.json``, ``scenario.toml``, ``episodes.csv``, ``generations.csv``,
``traces/*.mcap``); imports nothing from the attackers, the campaign runner or the simulator.
Its modules, in the order a report is built: :mod:`~ast_toolkit.analysis.rundata` (a run folder
read and checked, every failure named), :mod:`~ast_toolkit.analysis.contents` (what the report
holds, with :mod:`~ast_toolkit.analysis.features` and :mod:`~ast_toolkit.analysis.figures`),
:mod:`~ast_toolkit.analysis.tables` (its tables and texts, built once) and
:mod:`~ast_toolkit.analysis.writers` (Markdown and HTML); :mod:`~ast_toolkit.analysis.report`
runs them.
"""
