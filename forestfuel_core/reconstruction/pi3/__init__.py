"""Pi3, the feed-forward multi-view reconstruction network, and the Pi-Long machinery around it.

- `model`: a clean-room Pi3 that loads the official checkpoint with strict=True;
- `weights`: finds, checks (safetensors only) and loads that checkpoint, and the synthetic
  weights of the parity fixture; `preprocess` resizes frames as Pi-Long does;
  `inference` runs the network (bf16 autocast, fp32 heads);
- `chunks`, `loops`, `pose_graph`: Pi-Long's chunk schedule and overlap Sim3, loop pairs from
  the GES geometry, and the chunk-level Sim3 pose graph. `reconstruction.pilong` strings them
  together into the backend.
"""

from forestfuel_core.reconstruction.pi3.model import Pi3, Pi3Config, Pi3Output

__all__ = ["Pi3", "Pi3Config", "Pi3Output"]
