"""Highway merging on real NGSIM data: loading, BC policy, safety filters, closed-loop simulation.

Data flows one way: :mod:`~safeopt.merge.data` -> :mod:`~safeopt.merge.features` ->
:mod:`~safeopt.merge.bc` (torch) -> :mod:`~safeopt.merge.filters` -> :mod:`~safeopt.merge.sim` ->
:mod:`~safeopt.merge.metrics` -> :mod:`~safeopt.merge.report`. Submodules are imported explicitly
(``from safeopt.merge.scene import Scene``) so that importing the package stays light (no torch).
"""
