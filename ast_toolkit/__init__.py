"""ast_toolkit: adaptive stress testing of a COM/MON fly-by-wire pitch law on a JSBSim A320 landing.

Layers, data flowing one way: ``scenario`` (validated TOML) -> ``sim`` (aircraft, operator, lanes,
monitor, oracles; ``sim.core.rollout`` is the fast path) -> ``env`` (the gymnasium shell) -> ``cli``.
"""

__version__ = "0.1.0"
