"""The benchmarks, importable: ``winjax bench ...`` and the thin scripts in ``benchmarks/`` run them.

* `winjax.bench.cli`: ``winjax bench convergence``, the command line of the experiment
  (`winjax.experiments`: wall-clock to convergence, M1 against M2 over seeds);
* `winjax.bench.env_throughput`, `winjax.bench.train_throughput`, `winjax.bench.eval_cost`: speed
  beside bare MuJoCo and brax;
* `winjax.bench.scaling`: several devices of one host;
* `winjax.bench.tune_learner`, `winjax.bench.backend_agreement`: the learner's reliability and the
  backends' agreement;
* `winjax.bench.provenance`: the one result schema they all write.
"""
