"""Layer 6: evaluation as pure functions returning (metrics, predictions) (docs/design.md section 7).

- :mod:`~stereocalib.evaluation.network`: a network on a dataset split, through the one estimator.
- :mod:`~stereocalib.evaluation.refined`: the ``geometric`` and ``hybrid`` rows of the geometric refinement.
- :mod:`~stereocalib.evaluation.metrics`: NMAE, MAE, medians, HFoV accuracy, AUC.
- :mod:`~stereocalib.evaluation.report`: metrics.json, metrics.md, predictions.csv and figures of one cell.
- :mod:`~stereocalib.evaluation.plots`: the figures.
"""
