"""Environment throughput: control and physics steps/s against batch size (also ``winjax bench env``).

Usage: ``python benchmarks/env_throughput.py --help``; the code is `winjax.bench.env_throughput`.
"""

from winjax.bench.env_throughput import main

if __name__ == "__main__":
    main()
