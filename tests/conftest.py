"""Test-wide setup.

OpenMP's busy-waiting makes torch's 2-thread CPU kernels up to 100x slower on a loaded 2-core machine; passive
waiting must be chosen before torch is first imported.

Hypothesis draws new examples on every local run (so that runs keep finding cases); under CI (``CI`` set) the
examples are derandomized, the same on every run, so that a CI verdict can be reproduced. A case found locally is
fixed and then kept as a plain regression test.
"""

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from hypothesis import settings  # noqa: E402

settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
