"""Wall-clock to convergence (M1 against M2 over seeds, demonstrations and N, with peers).

Usage: ``python benchmarks/convergence.py --preset shaped-cpu-quick`` (the same as ``winjax bench convergence``);
``--help`` lists the options. See `winjax.experiments` for what it measures and how.
"""

import sys

from winjax.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "convergence", *sys.argv[1:]]))
