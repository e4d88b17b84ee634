"""PPO env steps/s beside the rollout and brax's PPO: `winjax.bench.train_throughput` (``--help``)."""

from winjax.bench.train_throughput import main

if __name__ == "__main__":
    main()
