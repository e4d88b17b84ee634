"""Eval cost: what a step of the convergence benchmark's evaluation costs, and why.

Usage: ``python benchmarks/eval_cost.py --help``; the code is `winjax.bench.eval_cost`.
"""

from winjax.bench.eval_cost import main

if __name__ == "__main__":
    main()
