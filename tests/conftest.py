# --- Hypothesis profiles (tests/test_properties.py) ------------------------------------------
# "ci" (the default): derandomized, a fixed number of examples, fits the CI budget.
# "dev": fewer examples, random, for quick local iterations.
# "deep": thousands of examples, random, to run by hand:
#     HYPOTHESIS_PROFILE=deep python -m pytest tests/test_properties.py
import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", max_examples=60, derandomize=True, database=None, deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile(
    "dev", max_examples=20, deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile(
    "deep", max_examples=3000, deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
