"""Environment steps/s against batch size: `winjax.bench.env_throughput` (``--help``)."""

from winjax.bench.env_throughput import main

if __name__ == "__main__":
    main()
