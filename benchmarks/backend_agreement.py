"""Do the physics backends agree? C MuJoCo against MJX JAX and MJX Warp, same actions.

Usage: ``python benchmarks/backend_agreement.py --help``; the code is `winjax.bench.backend_agreement`.
"""

import sys

from winjax.bench.backend_agreement import main

if __name__ == "__main__":
    sys.exit(main())
