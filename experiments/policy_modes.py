"""A trained PPO/IPG policy's two modes, sampled and deterministic.

``python experiments/policy_modes.py ARGS`` is ``jaxvis eval ARGS`` (``--help`` lists the
options), kept so that the commands of the README and the docs work in a checkout.
"""

import sys

from jaxvis.commands import main

if __name__ == "__main__":
    sys.exit(main(["eval", *sys.argv[1:]]))
