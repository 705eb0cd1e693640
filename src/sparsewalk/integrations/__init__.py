"""Optional bridges to other RL libraries. The core never imports this package; each module here needs its
own extra (``pip install 'sparsewalk[rsl-rl]'`` for :mod:`sparsewalk.integrations.rsl_rl`)."""

from __future__ import annotations


class IntegrationUnavailable(ImportError):
    """An integration's library is not installed, or its installed version is outside the supported range."""


__all__ = ["IntegrationUnavailable"]
