"""Layer 5: the one estimator (docs/design.md sections 5 and 9).

:class:`~stereocalib.inference.calibrator.Calibrator` turns stereo pairs into typed
:class:`~stereocalib.inference.calibration.Calibration` results; ``predict``, ``evaluate``, the benchmark's network
and hybrid rows, validation measurement, ONNX export and shipping all go through it.
"""
