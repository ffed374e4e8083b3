"""Optional dependencies: one clear line naming the extra to install, never a traceback.

``pyproject.toml`` groups them as extras (``plot``: matplotlib; ``snapshots``:
swiftsimio, sarracen).  Code that needs one calls :func:`require` at the point of
use; ``sphstudy``'s command line turns :class:`MissingExtra` into that one line and
exit code 2.
"""

from __future__ import annotations

import importlib

__all__ = ["MissingExtra", "require"]


class MissingExtra(ImportError):
    """An optional dependency is not installed; the message says which extra brings it."""


def require(module: str, extra: str, purpose: str):
    """Import ``module`` or raise :class:`MissingExtra` naming ``pip install "sphstudy[extra]"``."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtra(f"{purpose} needs {module.split('.')[0]}, which is not installed "
                           f"({exc}); install it with: pip install \"sphstudy[{extra}]\"") from None
