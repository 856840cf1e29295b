"""Requirements as Signal Temporal Logic: parse, check, and evaluate them on an episode.

A requirement is a scenario's ``[[requirements]]`` table: a ``name`` (a slug: it becomes the
episodes.csv columns ``req_<name>_rho`` and ``req_<name>_s``), an STL ``formula`` over the episode
signals (:data:`~ast_toolkit.contract.COLUMNS`, units in the names) and a ``description``. The
language and the monitor are `sentil <https://pypi.org/project/sentil/>`_'s (chosen over rtamt and
pybanquo for speed, past-time operators, parse positions and its licence: README "Requirements"):
``always``/``G``, ``eventually``/``F``, ``historically``/``H``, ``once``/``O``, ``until``, ``since``,
``not``, ``and``, ``or``, ``->``, comparisons and arithmetic; intervals ``[a,b]`` in seconds of
simulated time (``[a:b]`` is accepted too and read as ``[a,b]``).

The trace a formula sees (:func:`signal_trace`): one sample per frame, at the frame's start time
``t_s``, with every column of the frame's row, then one **terminal sample** at the time of the state
after the last frame, where the oracles look last: its aircraft columns
(:data:`~ast_toolkit.contract.AIRCRAFT_COLUMNS`) are that state (:attr:`Episode.terminal`), the
other columns (action, lanes, monitor) hold the last frame's values. A loss of control, or a tail
strike on the frame that ends the episode, is seen only there.

Semantics (discrete time, the standard robustness of Donzé and Maler): the robustness ρ is
evaluated at the first sample; ρ < 0 is falsified, ρ >= 0 satisfied. Past the end of an episode
there are no samples: a bounded future operator quantifies over the samples inside its window that
exist, so ``eventually[0,15] p`` in the last 15 s of an episode (one cut short by a trip, say) holds
only if p comes before the episode ends (the strong finite-trace reading: an episode cut short
falsifies a liveness requirement); a window wholly past the end is empty: ``eventually`` is then
false (-inf), ``always`` true (+inf). Past operators at the start likewise see only the samples
since t = 0. Infinite robustness is capped at +-:data:`ROBUSTNESS_CAP` so that it can be a fitness.

Nothing here imports the simulator: traces and analysis use it too.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import sentil

from ast_toolkit.contract import AIRCRAFT_COLUMNS, COLUMN_INDEX, COLUMNS, REQUIREMENT_EVENT, Episode, Event

#: A requirement's name: lower-case letters, digits and '_', starting with a letter.
NAME_PATTERN = r"^[a-z][a-z0-9_]*$"
#: |robustness| above this (an empty window's +-inf) is written as this.
ROBUSTNESS_CAP = 1.0e6

_POSITION = re.compile(r"line (\d+), column (\d+)")
_COLON_INTERVAL = re.compile(r"\[\s*([^\[\]:,]+?)\s*:\s*([^\[\]:,]+?)\s*\]")


class RequirementError(ValueError):
    """A formula that does not parse or names a signal that is not an episode column.

    Attributes:
        column: the 1-based column of the formula where the problem is (None when not known).
    """

    def __init__(self, message: str, column: int | None = None):
        super().__init__(message)
        self.column = column


def rho_column(name: str) -> str:
    """The episodes.csv column of requirement ``name``'s robustness."""
    return f"req_{name}_rho"


def time_column(name: str) -> str:
    """The episodes.csv column of the time requirement ``name`` was falsified at, s (empty if not)."""
    return f"req_{name}_s"


def by_column(name: str) -> str:
    """The episodes.csv column of the sub-formula that decided requirement ``name``'s falsification."""
    return f"req_{name}_by"


def requirement_columns(names: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """The episodes.csv columns of the requirements ``names``, in order: each one's robustness, time
    of falsification and deciding sub-formula (the last two empty when it holds)."""
    return tuple(c for n in names for c in (rho_column(n), time_column(n), by_column(n)))


def parse(formula: str) -> sentil.Formula:
    """The parsed formula; :class:`RequirementError` (one line: the position, what was expected, and
    the signals allowed) when it does not parse or names a signal that is not an episode column."""
    text = _COLON_INTERVAL.sub(r"[\1,\2]", formula)  # [a:b] as the issue writes it, read as [a,b]
    try:
        phi = sentil.Formula.parse(text)
    except sentil.ParseError as err:
        msg = str(err).splitlines()[0] if str(err) else "parse error"
        m = _POSITION.search(msg)
        col = int(m.group(2)) if m else None
        raise RequirementError(f"does not parse: {msg}; the signals allowed are the episode columns: "
                               f"{', '.join(COLUMNS)}", col) from None
    unknown = [v for v in phi.variables if v not in COLUMN_INDEX]
    if unknown:
        m = re.search(rf"(?<![A-Za-z0-9_]){re.escape(unknown[0])}(?![A-Za-z0-9_])", formula)
        col = m.start() + 1 if m else None
        raise RequirementError(
            f"unknown signal {unknown[0]!r} at column {col}; the signals allowed are the episode columns: "
            f"{', '.join(COLUMNS)}", col)
    return phi


def signal_trace(column: Callable[[str], np.ndarray], terminal: np.ndarray | None,
                 signals: list[str] | tuple[str, ...]) -> sentil.Trace:
    """The sentil trace of an episode's ``signals``: one sample per frame, then the terminal sample.

    Args:
        column: the (T,) array of a column by name (``episode.__getitem__``, ``trace.__getitem__``).
        terminal: the (len(AIRCRAFT_COLUMNS),) state after the last frame, or None (no terminal
            sample: an episode record from before it was kept).
        signals: the columns the formulas read.
    """
    t_s = np.asarray(column("t_s"), dtype=np.float64)
    cols = {s: np.asarray(column(s), dtype=np.float64) for s in signals}
    if terminal is not None and t_s.size and float(terminal[0]) > float(t_s[-1]):
        t_s = np.append(t_s, float(terminal[0]))
        for s in signals:
            last = terminal[AIRCRAFT_COLUMNS.index(s)] if s in AIRCRAFT_COLUMNS else cols[s][-1]
            cols[s] = np.append(cols[s], float(last))
    return sentil.Trace(t_s, cols)


@dataclass(frozen=True)
class Verdict:
    """One requirement on one episode.

    Attributes:
        name: the requirement's name.
        robustness: ρ at the first sample, capped at +-ROBUSTNESS_CAP; < 0 falsified.
        time_s: falsified: the simulated time at which the deciding sub-formula is first violated
            (for ``always p``, the first sample where p is false, as an oracle's first firing); else None.
        decided_by: falsified: that sub-formula, as text; else None.
    """

    name: str
    robustness: float
    time_s: float | None = None
    decided_by: str | None = None

    @property
    def falsified(self) -> bool:
        return self.robustness < 0.0


class Requirements:
    """A scenario's requirements, parsed once: ``specs`` are (name, formula, description) triples."""

    def __init__(self, specs: list[tuple[str, str, str]] | tuple[tuple[str, str, str], ...]):
        self.names = tuple(n for n, _, _ in specs)
        self.formulas = {n: f for n, f, _ in specs}
        self.parsed = {n: parse(f) for n, f, _ in specs}
        self._ast = {n: json.loads(phi.to_json()) for n, phi in self.parsed.items()}
        self.signals = sorted({v for phi in self.parsed.values() for v in phi.variables} | {"t_s"})

    def evaluate_trace(self, trace: sentil.Trace, t_s: np.ndarray) -> list[Verdict]:
        """Each requirement's verdict on ``trace`` (whose sample times are ``t_s``)."""
        out = []
        for name in self.names:
            rho = self.parsed[name].robustness_signal(trace)
            r0 = _cap(float(rho[0])) if rho.size else ROBUSTNESS_CAP
            if r0 < 0.0:
                node, i = _decide(self._ast[name], trace, t_s, 0)
                out.append(Verdict(name, r0, float(t_s[i]), str(sentil.Formula.from_json(json.dumps(node)))))
            else:
                out.append(Verdict(name, r0))
        return out

    def evaluate(self, column: Callable[[str], np.ndarray], terminal: np.ndarray | None) -> list[Verdict]:
        """Each requirement's verdict on an episode given by its columns and terminal state
        (:func:`signal_trace`); an empty episode satisfies every requirement."""
        if not self.names:
            return []
        trace = signal_trace(column, terminal, self.signals)
        t_s = np.asarray(column("t_s"), dtype=np.float64)
        if terminal is not None and t_s.size and float(terminal[0]) > float(t_s[-1]):
            t_s = np.append(t_s, float(terminal[0]))
        if t_s.size == 0:
            return [Verdict(n, ROBUSTNESS_CAP) for n in self.names]
        return self.evaluate_trace(trace, t_s)

    def evaluate_episode(self, episode: Episode) -> list[Verdict]:
        """Each requirement's verdict on ``episode`` (its frames and its terminal state)."""
        return self.evaluate(episode.__getitem__, episode.terminal)


def mark_falsified(episode: Episode, verdicts: list[Verdict], formulas: dict[str, str]) -> None:
    """Add a :data:`~ast_toolkit.contract.REQUIREMENT_EVENT` to ``episode`` for each falsified
    verdict, at its time, after the events of the same time (the events stay in time order)."""
    for v in verdicts:
        if not v.falsified:
            continue
        ev = Event(float(v.time_s), REQUIREMENT_EVENT, {"name": v.name, "robustness": v.robustness,
                                                        "decided_by": v.decided_by, "formula": formulas[v.name]})
        k = len(episode.events)
        while k > 0 and episode.events[k - 1].time_s > ev.time_s:
            k -= 1
        episode.events.insert(k, ev)


def verdict_row(names: tuple[str, ...], verdicts: list[Verdict] | None) -> dict[str, Any]:
    """The episodes.csv cells of the requirements ``names`` (:func:`requirement_columns`): robustness,
    time and deciding sub-formula of a falsified one; None each without verdicts (invalid episode)."""
    by_name = {v.name: v for v in verdicts or ()}
    row: dict[str, Any] = {}
    for n in names:
        v = by_name.get(n)
        row[rho_column(n)] = None if v is None else v.robustness
        row[time_column(n)] = None if v is None else v.time_s
        row[by_column(n)] = None if v is None else v.decided_by
    return row


def robustness_fitness(verdicts: list[Verdict], name: str | None) -> float:
    """Minus the robustness of requirement ``name``, or of the least robust of ``verdicts``: the
    fitness of ``campaign.objective = "robustness"`` (> 0: falsified).

    Raises:
        ValueError: no verdicts (a scenario without ``[[requirements]]``; the scenario schema
            refuses that objective without them).
    """
    if not verdicts:
        raise ValueError('campaign.objective = "robustness" needs at least one [[requirements]] table')
    if name is not None:
        return -next(v.robustness for v in verdicts if v.name == name)
    return -min(v.robustness for v in verdicts)


def _cap(x: float) -> float:
    if math.isnan(x):
        raise ValueError("robustness is NaN")
    return max(-ROBUSTNESS_CAP, min(ROBUSTNESS_CAP, x))


_WINDOWED = {"Always": "future", "Eventually": "future", "Historically": "past", "Once": "past"}


def _window(t_s: np.ndarray, i: int, bounds: dict[str, Any], direction: str) -> np.ndarray:
    """The sample indices of the window ``bounds`` (s) at sample i, future or past."""
    lo = float(bounds["lower"])
    hi = math.inf if bounds["upper"] is None else float(bounds["upper"])
    eps = 1e-9
    if direction == "future":
        dt = t_s - t_s[i]
    else:
        dt = t_s[i] - t_s
    return np.flatnonzero((dt >= lo - eps) & (dt <= hi + eps))


def _decide(node: dict[str, Any], trace: sentil.Trace, t_s: np.ndarray, i: int) -> tuple[dict[str, Any], int]:
    """The sub-formula and the sample that decided the falsification of ``node`` at sample i: down
    the operator that chose the value (the first violated sample of an ``always`` or
    ``historically``, the least robust operand of an ``and``, the consequent of a falsified ``->``,
    the most robust operand or sample of an ``or``, ``eventually`` or ``once``), to a predicate, a
    negation, an ``until``/``since``/``next`` or an empty window."""
    while True:
        (op, arg), = node.items()
        if op in _WINDOWED:
            bounds, child = arg
            idx = _window(t_s, i, bounds, _WINDOWED[op])
            if idx.size == 0:
                return node, i
            rho = _signal(child, trace)[idx]
            if op in ("Always", "Historically"):  # the first sample where the child is violated
                neg = np.flatnonzero(rho < 0.0)
                i = int(idx[neg[0] if neg.size else int(np.argmin(rho))])
            else:  # every sample of the window violates the child: the one nearest to holding
                i = int(idx[int(np.argmax(rho))])
            node = child
        elif op == "Implies":
            node = arg[1]
        elif op in ("And", "Or"):
            vals = [float(_signal(c, trace)[i]) for c in arg]
            node = arg[int(np.argmin(vals) if op == "And" else np.argmax(vals))]
        else:
            return node, i


def _signal(node: dict[str, Any], trace: sentil.Trace) -> np.ndarray:
    return sentil.Formula.from_json(json.dumps(node)).robustness_signal(trace)
