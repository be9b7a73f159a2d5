"""The simulated world that stands in for every piece of hardware."""
