"""Synthetic stereo data engine: a procedural street world ray-cast on the CPU, with exact disparity.

Public entry points: :func:`stereocalib.synth.render.render_samples` (``RenderedSample``, ``episode_of``)
and the rig presets in :mod:`stereocalib.synth.presets` (``PRESETS``, ``get_preset``).
"""
