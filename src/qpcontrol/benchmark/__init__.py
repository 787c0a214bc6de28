r"""The control-QP benchmark: a test set with closed-form references, qpbenchmark's metrics and ours, a report.

Modules, each importing only downward (the problem families and solvers below them):

* :mod:`.members` -- one test-set member: its program, its reference :math:`x^*, f^*` and provenance;
* :mod:`.families_lq`, :mod:`.families_ik` -- the generators of the project's problem families;
* :mod:`.testset` -- the whole set (or its CI slice), in a fixed order with stable names;
* :mod:`.presets` -- qpbenchmark's four presets (tolerances, time limit, per-solver settings);
* :mod:`.metrics` -- success, shifted geometric means, correct rates, errors against the reference;
* :mod:`.runner` -- one (member, solver, preset) solve into one record; the sweep over executors;
* :mod:`.warm` -- warm-started sequences of related QPs (an MPC closed loop, an IK trajectory);
* :mod:`.report` -- Markdown, performance-profile figures and the raw records (CSV or Parquet).

Nothing here is imported by the rest of the library; ``qpcontrol bench`` and
``benchmarks/control_qpbenchmark.py`` are its callers.
"""
