"""The simulated world that stands in for every piece of hardware."""

from fakes.world import World, default_world

__all__ = ["World", "default_world"]
