"""Evaluation: pairing players over seeds and positions, the paper's experiments, their reports."""
