"""The cost of the convergence benchmark's evals: `winjax.bench.eval_cost` (``--help``)."""

from winjax.bench.eval_cost import main

if __name__ == "__main__":
    main()
