"""``python -m winjax``: the ``winjax`` command."""

import sys

from winjax.cli import main

if __name__ == "__main__":
    sys.exit(main())
