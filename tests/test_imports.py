"""Import hygiene: the JAX subpackages do not import PyBullet.

A user of the networks, agents, replay buffer or losses alone (on another env, or on an
accelerator machine) should not pay for, or need, the simulator: ``import jaxvis`` registers
the env ids with string entry points (``jaxvis/envs/registration.py``), which import a robot's
module only when it is made. Each check runs in a fresh interpreter, as this process may have
imported PyBullet already.
"""

import subprocess
import sys

import pytest

JAX_SUBPACKAGES = ("jaxvis.networks", "jaxvis.agents", "jaxvis.replay", "jaxvis.losses")


@pytest.mark.parametrize("module", ["jaxvis", *JAX_SUBPACKAGES])
def test_importing_does_not_import_pybullet(module):
    code = f"import sys, {module}; print(sorted(m for m in sys.modules if 'pybullet' in m))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]"
