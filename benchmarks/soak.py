"""A long run's compilations and memory: `winjax.bench.soak` (``--help``)."""

from winjax.bench.soak import main

if __name__ == "__main__":
    raise SystemExit(main())
