"""Scaling over the devices of one host: env steps/s and wall-clock to the threshold.

Usage: ``python benchmarks/scaling.py --help``; the code is `winjax.bench.scaling`.
"""

from winjax.bench.scaling import main

if __name__ == "__main__":
    main()
