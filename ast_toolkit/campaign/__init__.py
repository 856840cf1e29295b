"""Campaigns: an attacker, an evaluator and a run folder, generation after generation.

:mod:`~ast_toolkit.campaign.loop` is the loop (:class:`Campaign`), :mod:`~ast_toolkit.campaign.resume`
what ``--resume`` may change and :mod:`~ast_toolkit.campaign.trace_choice` which episodes are saved as
traces. The run folder's format is :mod:`ast_toolkit.runfolder`'s.
"""

from ast_toolkit.campaign.loop import (  # noqa: F401
    INVALID_STREAK,
    Campaign,
    CampaignError,
    CampaignStopped,
    Progress,
    episode_seed,
    invalid_frame,
    invalid_reason,
)
