"""How many updates the shaped task's learner needs to reach the success threshold, per setting.

Usage: ``python benchmarks/tune_learner.py --help``; the code is `winjax.bench.tune_learner`.
"""

import sys

from winjax.bench.tune_learner import main

if __name__ == "__main__":
    sys.exit(main())
