"""Scaling over the devices of one host: `winjax.bench.scaling` (``--help``)."""

from winjax.bench.scaling import main

if __name__ == "__main__":
    main()
