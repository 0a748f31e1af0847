"""Test-wide settings: property tests draw the same examples on every run, so CI does not depend
on luck; `HYPOTHESIS_PROFILE=explore pytest` draws fresh random examples instead."""
import os

from hypothesis import settings

settings.register_profile("deterministic", derandomize=True, database=None)
settings.register_profile("explore", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))
