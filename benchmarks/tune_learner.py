"""The learner's updates to the success threshold, per setting: `winjax.bench.tune_learner` (``--help``)."""

import sys

from winjax.bench.tune_learner import main

if __name__ == "__main__":
    sys.exit(main())
