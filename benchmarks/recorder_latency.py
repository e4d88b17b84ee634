"""The web recorder's loop against its 60 Hz deadline, a browser connected: `winjax.bench.recorder_latency`."""

from winjax.bench.recorder_latency import main

if __name__ == "__main__":
    raise SystemExit(main())
