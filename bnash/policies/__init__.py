"""Policies behind one interface: exported networks, the noop partner, simple baselines."""
