"""``python -m jaxvis COMMAND ...``: the ``jaxvis`` command (:mod:`jaxvis.commands`)."""

import sys

from jaxvis.commands import main

# The guard also keeps spawned env workers, which import this module as __mp_main__, from
# running the command again.
if __name__ == "__main__":
    sys.exit(main())
