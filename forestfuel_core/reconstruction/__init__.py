"""Reconstruction backends and readers; all produce a `Reconstruction`."""

from forestfuel_core.reconstruction.base import Reconstruction

__all__ = ["Reconstruction"]
