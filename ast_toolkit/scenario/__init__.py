"""Scenario files: TOML in, a validated and frozen :class:`Scenario` out.

A scenario is data. It is parsed with :mod:`tomllib` and validated by pydantic models in strict mode
that forbid unknown keys, check types (no number from a string or a boolean, no boolean from a
number), take finite numbers only, refuse control characters in strings, check ranges and know the
aircraft this toolkit has calibrated. Nothing in a scenario file is ever evaluated as code. A bad
file raises :class:`ScenarioError`: its first line names the file, the key, the bad value and what
is allowed (both bounds of a range, both keys of a rule between two keys); further problems follow,
one a line. The CLI turns it into exit code 2.

The models are the one source of truth for every key: its meaning and unit (``description``), its
range (the field's constraints) and its default. :func:`default_scenario_toml` writes them as the
documented default scenario (``ast-toolkit scenario init``), which is what
``scenarios/a320_landing.toml`` and the packaged copy :data:`DEFAULT_SCENARIO_PATH` hold.

Its modules, each importing only those before it:

* :mod:`~ast_toolkit.scenario.fields`: what a key allows (type, range, choices, length), read back
  from its declaration, in the words the messages and the documented file share;
* :mod:`~ast_toolkit.scenario.errors`: :class:`ScenarioError` and :class:`Problem`, the error types
  the models' rules raise, and the turning of pydantic's errors into one-line messages;
* :mod:`~ast_toolkit.scenario.section`: the base of every section (strict, frozen, finite) and
  the checks of free-form parameter tables;
* :mod:`~ast_toolkit.scenario.fcc`: the flight-control computer's section, the lanes' law, its
  per-lane overrides and the keys of a lane's own law (plug-in or FMU);
* :mod:`~ast_toolkit.scenario.models`: the other sections and :class:`Scenario`;
* :mod:`~ast_toolkit.scenario.load`: a file, its bytes or a mapping to a :class:`Scenario`;
* :mod:`~ast_toolkit.scenario.template`: the documented default scenario file.

Everything public is here too.
"""

from ast_toolkit.scenario.errors import Problem, ScenarioError  # noqa: F401
from ast_toolkit.scenario.fcc import LAW_KEYS, FccConfig, LaneOverride, LaneParams  # noqa: F401
from ast_toolkit.scenario.fields import SLUG_PATTERN, SLUG_TEXT  # noqa: F401
from ast_toolkit.scenario.load import (  # noqa: F401
    load_scenario,
    read_params_file,
    scenario_from_bytes,
    scenario_from_dict,
)
from ast_toolkit.scenario.models import (  # noqa: F401
    KNOWN_AIRCRAFT,
    AdversaryConfig,
    AircraftConfig,
    CampaignConfig,
    DispersionConfig,
    EpisodeConfig,
    MonitorConfig,
    OperatorConfig,
    OraclesConfig,
    Requirement,
    Scenario,
)
from ast_toolkit.scenario.section import MAX_PARAMS_DEPTH  # noqa: F401
from ast_toolkit.scenario.template import (  # noqa: F401
    DEFAULT_DESCRIPTION,
    DEFAULT_NAME,
    DEFAULT_SCENARIO_PATH,
    default_scenario_toml,
    oracle_requirements,
)
