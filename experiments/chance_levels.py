"""The chance-level table of the README.

``python experiments/chance_levels.py ARGS`` is ``jaxvis chance ARGS`` (``--help`` lists the
options), kept so that the commands of the README and the docs work in a checkout.
"""

import sys

from jaxvis.commands import main

if __name__ == "__main__":
    sys.exit(main(["chance", *sys.argv[1:]]))
