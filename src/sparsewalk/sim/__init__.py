"""Physics backends behind a small protocol."""

from sparsewalk.sim.backend import PhysicsBackend, SensorLayout, make_backend

__all__ = ["PhysicsBackend", "SensorLayout", "make_backend"]
