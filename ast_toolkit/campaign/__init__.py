"""Campaigns: an attacker, an evaluator and a run folder, generation after generation.

:mod:`~ast_toolkit.campaign.loop` is the loop (:class:`Campaign`), around its counters
(:mod:`~ast_toolkit.campaign.state`, which make its checkpoint); :mod:`~ast_toolkit.campaign.judge`
what a generation's episodes are worth (fitness, verdicts, what the attacker is told),
:mod:`~ast_toolkit.campaign.rows` what the row of each episode holds, :mod:`~ast_toolkit.campaign.resume` what ``--resume`` may
change and :mod:`~ast_toolkit.campaign.trace_choice` which episodes are saved as traces. The run folder's format is :mod:`ast_toolkit.runfolder`'s.
"""

from ast_toolkit.campaign.loop import (  # noqa: F401
    INVALID_STREAK,
    Campaign,
    CampaignError,
    CampaignStopped,
    Progress,
)
from ast_toolkit.campaign.rows import episode_row, invalid_frame, invalid_reason  # noqa: F401
from ast_toolkit.campaign.state import CampaignState  # noqa: F401
from ast_toolkit.seeds import episode_seed  # noqa: F401
