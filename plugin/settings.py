"""The provider's settings (Processing > Options > Providers > ForestFuel) and the engine
command they pick.

Its own module so that the algorithms read the setting without importing the provider, which
imports them (provider -> algorithms -> algorithm -> settings, no circle).
"""

from __future__ import annotations

from processing.core.ProcessingConfig import ProcessingConfig

from .engine import find_engine
from .styles import PLUGIN_DIR

ENGINE_SETTING = "FORESTFUEL_ENGINE"


def engine_command() -> list[str]:
    """The command that runs the engine, as the provider settings say (EngineNotFoundError if
    there is none)."""
    return find_engine(ProcessingConfig.getSetting(ENGINE_SETTING) or "", PLUGIN_DIR)
