"""Pi3, the feed-forward multi-view reconstruction network behind the Pi-Long backend.

`Pi3` is a clean-room implementation that loads the official checkpoint with strict=True;
`weights` finds, checks and loads that checkpoint; `preprocess` resizes frames as upstream does.
"""

from forestfuel_core.reconstruction.pi3.model import Pi3, Pi3Config, Pi3Output

__all__ = ["Pi3", "Pi3Config", "Pi3Output"]
