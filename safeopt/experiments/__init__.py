"""The toolkit's experiments: one module per experiment, each a frozen config and a pure ``run``.

Every experiment module has

* a frozen config dataclass (with ``quick``, a smaller instance for a smoke run) that says everything
  the experiment needs, checked when it is built;
* ``run(config)``, which reads its inputs (through the loaders the config names) and computes, but
  writes nothing: it returns a :class:`~safeopt.experiments.report.Report` of tables (DataFrames),
  texts, figures (callables that draw them) and the lines to print.

:func:`~safeopt.experiments.report.write_report` writes a report into a folder, each file atomically;
the command line (``safeopt plan``, ``imitate``, ``gridworld``, ``merge``, ``reproduce``) only parses
its arguments into a config, calls ``run`` and writes the report into a staging folder that replaces
``--out`` when the run ends.

The experiments:

* :mod:`~safeopt.experiments.planning`: VI, PI and both LPs on every backend (``safeopt plan``);
* :mod:`~safeopt.experiments.imitation`: every imitation method on the gridworld or the user's own MDP
  (``safeopt imitate``);
* :mod:`~safeopt.experiments.gridworld_safety`: thesis section 4.3, unsafe sets, switching and the safe
  imitation LP (``safeopt gridworld``);
* :mod:`~safeopt.experiments.merge`: BC and the safety filters on the NGSIM merges (``safeopt merge``);
  its core, :func:`~safeopt.experiments.comparison.run_comparison`, is also what each trial of
  :mod:`safeopt.sweep` runs.

The package imports none of its modules, so that ``safeopt plan`` does not load the merge code; import
the module you need (``from safeopt.experiments.merge import run_comparison``).
"""
