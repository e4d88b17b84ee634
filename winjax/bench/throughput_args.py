"""The options of the training-throughput benchmark (`winjax.bench.train_throughput`), shared with
``winjax bench train``."""

from __future__ import annotations

import argparse
import os


def add_train_throughput_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Adds the training-throughput benchmark's options to ``p``; returns it."""
    p.add_argument("--backend", choices=("c", "mjx"), default="c", help="physics backend")
    p.add_argument("--impl", choices=("jax", "warp"), default="jax", help="MJX implementation")
    p.add_argument("--num-envs", type=int, nargs="+", default=[16, 64], help="batch sizes, a row each")
    p.add_argument("--unroll", type=int, default=16, help="unroll length T per update")
    p.add_argument("--minibatches", type=int, default=4, help="minibatches per epoch")
    p.add_argument("--epochs", type=int, default=4, help="epochs per update")
    p.add_argument("--hidden", type=int, nargs="+", default=[64, 64], help="policy and value MLP widths")
    p.add_argument("--updates-per-call", type=int, default=4, help="K: updates per timed chunk")
    p.add_argument("--max-steps", type=int, default=1000, help="episode length (time limit)")
    p.add_argument("--reps", type=int, default=3, help="timed calls per measurement (the best counts)")
    p.add_argument("--no-brax", action="store_true", help="skip brax's PPO")
    p.add_argument("--no-rollout", action="store_true", help="skip rollout alone")
    p.add_argument("--contacts-per-env", type=int, default=24, help="MJX Warp contact buffer per env")
    p.add_argument("--warp-graph-mode", default=None, help="EnvConfig.warp_graph_mode (None: MJX's choice)")
    p.add_argument(
        "--out",
        default=os.path.join("runs", "train_throughput.json"),
        help="JSON results path (rewritten after every row)",
    )
    return p
