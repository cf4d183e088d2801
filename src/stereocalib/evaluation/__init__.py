"""Benchmark evaluation of methods that are not a single network checkpoint.

- :mod:`~stereocalib.evaluation.refined`: the ``geometric`` and ``hybrid`` rows of the geometric refinement.
"""

from stereocalib.evaluation.refined import evaluate_geometric, evaluate_hybrid, write_results

__all__ = ["evaluate_geometric", "evaluate_hybrid", "write_results"]
