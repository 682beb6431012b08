"""Run a sweep file's grid of runs.

``python experiments/sweep.py ARGS`` is ``jaxvis sweep ARGS`` (``--help`` lists the
options), kept so that the commands of the README and the docs work in a checkout.
"""

import sys

from jaxvis.commands import main

if __name__ == "__main__":
    sys.exit(main(["sweep", *sys.argv[1:]]))
