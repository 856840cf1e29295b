"""Traces: one self-contained MCAP file per saved episode, read back bit for bit, review in Rerun.

One module a job, in the order a trace goes through them:

* :mod:`~ast_toolkit.traces.schema`: the protobuf messages and channels, built from the columns;
* :mod:`~ast_toolkit.traces.record`: what a trace records (the format's names and version, the
  metadata record built from an episode) and :class:`Trace`, what reading gives back;
* :mod:`~ast_toolkit.traces.write`: :func:`write_trace` (atomic);
* :mod:`~ast_toolkit.traces.container`: the MCAP container's checks, where a missing, truncated or
  corrupt file becomes one :class:`TraceError`, and :func:`read_metadata`;
* :mod:`~ast_toolkit.traces.decode`: :func:`read_trace`, for the three trace formats;
* :mod:`~ast_toolkit.traces.view`: logs traces to Rerun with a blueprint (imports ``rerun``; not
  imported here, so writing traces does not pay for it).

Reading and writing traces loads neither the simulator nor JSBSim; re-flying one does, and lives
beside the simulator: :func:`ast_toolkit.sim.replay.replay_trace` compares bit for bit. The
documentation's Traces page (``docs/traces.md``) describes the format for a user.
"""

from ast_toolkit.traces.container import read_metadata
from ast_toolkit.traces.decode import read_trace
from ast_toolkit.traces.record import Trace, TraceError, event_text
from ast_toolkit.traces.write import write_trace

__all__ = [
    "Trace",
    "TraceError",
    "event_text",
    "read_metadata",
    "read_trace",
    "write_trace",
]
