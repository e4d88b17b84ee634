"""Do the physics backends agree? `winjax.bench.backend_agreement` (``--help``)."""

import sys

from winjax.bench.backend_agreement import main

if __name__ == "__main__":
    sys.exit(main())
