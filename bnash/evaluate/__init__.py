"""Evaluation: pairing policies in the simulator, statistics, figures."""
