"""Paper-style figures, a results table and tests of the paper's claims.

``python experiments/plot.py ARGS`` is ``jaxvis report ARGS`` (``--help`` lists the
options), kept so that the commands of the README and the docs work in a checkout.
"""

import sys

from jaxvis.commands import main

if __name__ == "__main__":
    sys.exit(main(["report", *sys.argv[1:]]))
