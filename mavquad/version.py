"""The mavquad version (one place; the package root and the tools that stamp files read it)."""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]
