"""Traces: one self-contained MCAP file per saved episode, read back bit for bit, review in Rerun.

* :mod:`~ast_toolkit.traces.schema`: the protobuf messages and channels, built from the columns;
* :mod:`~ast_toolkit.traces.mcap_io`: :func:`write_trace` (atomic) and :func:`read_trace`;
* :mod:`~ast_toolkit.traces.view`: logs traces to Rerun with a blueprint (imports ``rerun``; not
  imported here, so writing traces does not pay for it).

Reading and writing traces loads neither the simulator nor JSBSim; re-flying one does, and lives
beside the simulator: :func:`ast_toolkit.sim.replay.replay_trace` compares bit for bit.
"""

from ast_toolkit.traces.mcap_io import Trace, TraceError, read_trace, write_trace

__all__ = [
    "Trace",
    "TraceError",
    "read_trace",
    "write_trace",
]
