"""What an untrained policy finds on the paper's task, per departure from the paper: `winjax.bench.exploration` (``--help``)."""

from winjax.bench.exploration import main

if __name__ == "__main__":
    raise SystemExit(main())
