"""The paper's experiment as a library: wall-clock to convergence, M1 against M2 agents with many seeds.

* `winjax.experiments.spec`: the criteria, the settings and the named presets (`preset`), each a
  training preset with the experiment's axes;
* `winjax.experiments.run`: the agents in groups of one compiled program, the lone agent, the peers,
  and a whole experiment (`run_experiment`, `run_solo_only`);
* `winjax.experiments.analysis` and `winjax.experiments.stats`: censored time to threshold and its
  statistics; `winjax.experiments.curves`: the curves of a run;
* `winjax.experiments.report`, `winjax.experiments.plots`: the text report and the figures;
* `winjax.experiments.record`: the results file; `winjax.experiments.merge`: several files as one.

Time to threshold is read off the eval history with criteria fixed before the run (`Criteria`) and
censored at the budget. ``winjax bench convergence`` (`winjax.bench.cli`) is its command line. The
package exports the names most scripts need; the report of a results dict is
`winjax.experiments.report.report`.
"""

from winjax.experiments.merge import merge_results
from winjax.experiments.report import report_file
from winjax.experiments.run import run_experiment, run_solo_only, warp_sized, warp_sized_for
from winjax.experiments.spec import PRESETS, ConvergencePreset, Criteria, Setting, preset

__all__ = [
    "PRESETS",
    "ConvergencePreset",
    "Criteria",
    "Setting",
    "merge_results",
    "preset",
    "report_file",
    "run_experiment",
    "run_solo_only",
    "warp_sized",
    "warp_sized_for",
]
