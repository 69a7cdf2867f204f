"""Test-wide setup.

OpenMP's busy-waiting makes torch's 2-thread CPU kernels up to 100x slower on a loaded 2-core machine; passive
waiting must be chosen before torch is first imported.
"""

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
