"""Training throughput: winjax's PPO against the rollout alone and brax's PPO (also ``winjax bench train``).

Usage: ``python benchmarks/train_throughput.py --help``; the code is `winjax.bench.train_throughput`.
"""

from winjax.bench.train_throughput import main

if __name__ == "__main__":
    main()
