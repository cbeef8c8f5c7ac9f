"""Safety filters for the merge: every filter implements :class:`safeopt.merge.scene.SafetyFilter`.

- :mod:`~safeopt.merge.filters.rule`: the thesis's hierarchical rule-based filter (eqs. 5.3-5.5).
- :mod:`~safeopt.merge.filters.qp`, :mod:`~safeopt.merge.filters.predictive`: QP-based filters.
"""
