"""bnash: Bayes-Nash coordination with imperfect humans, on the 2019 Overcooked benchmark."""

__version__ = "0.1.0"
