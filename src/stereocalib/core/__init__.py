"""Layer 1: the camera model shared by every other layer (docs/design.md sections 1 and 9).

``params`` (parameter names, units and orders), ``camera`` (:class:`StereoRig`, numpy), ``geometry`` (the same
model batched and differentiable in torch), ``images`` (decoding and resizing images), ``fusion``
(inverse-variance fusion). Importing this package loads nothing; ``params`` needs no numpy.
"""
