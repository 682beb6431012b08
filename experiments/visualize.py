"""Attention maps, Grad-CAM maps and an evaluation video of a trained agent.

``python experiments/visualize.py ARGS`` is ``jaxvis visualize ARGS`` (``--help`` lists the
options), kept so that the commands of the README and the docs work in a checkout.
"""

import sys

from jaxvis.commands import main

if __name__ == "__main__":
    sys.exit(main(["visualize", *sys.argv[1:]]))
