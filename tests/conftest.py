"""Test-suite configuration: hypothesis runs derandomized by default, so every run (and CI) draws the
same examples; ``HYPOTHESIS_PROFILE=explore`` draws fresh random examples to search for new failures
(add any it finds as an ``@example``)."""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("deterministic", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))
