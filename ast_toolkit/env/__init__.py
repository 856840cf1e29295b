"""Gymnasium environments; importing this package registers them."""

from gymnasium.envs.registration import register, registry

ENV_ID = "ast_toolkit/A320LandingCOMMON-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="ast_toolkit.env.landing:A320LandingEnv")

__all__ = ["ENV_ID"]
