"""sparsewalk: learning to walk over risky sparse footholds (MuJoCo)."""

__version__ = "0.1.0"
