"""Test-suite settings.

Hypothesis draws the same examples on every run (``derandomize``), so a CI run is reproducible and a red one is
not a dice roll; ``HYPOTHESIS_PROFILE=explore make test`` draws new random examples (and 10x as many) to hunt for
cases the fixed ones miss — when it finds one, add it to the test as an ``@example``.
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("fixed", derandomize=True)
settings.register_profile("explore", max_examples=1000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fixed"))
