"""Pickups away from the demonstrations': `winjax.bench.pickups` (``--help``)."""

from winjax.bench.pickups import main

if __name__ == "__main__":
    raise SystemExit(main())
