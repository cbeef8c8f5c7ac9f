"""The QP safety filter: the smallest W-weighted change to the BC action that keeps the distances.

- :mod:`.config`: :class:`QPFilterConfig`, the validated parameters;
- :mod:`.constraints`: :func:`build_constraints`, the rows ``G a <= h`` (distance, gap, bounds);
- :mod:`.soft`: :func:`soft_qp`, the exact soft QP of the first fallback;
- :mod:`.seek`: :func:`gap_seek_reference`, the modified reference of a stalled merge;
- :mod:`.plan`: :class:`MergePlan`, :func:`plan_reference`, the lane change planned before the gore;
- :mod:`.filter`: :class:`QPSafetyFilter` and its factories (``safeopt merge --filters qp / qp-assist /
  qp-merge``).

docs/qp_filter.md derives every row and states every guarantee.
"""

from safeopt.merge.filters.qp.config import QPFilterConfig
from safeopt.merge.filters.qp.constraints import OTHERS, ROW_NAMES, SIDES, QPConstraints, build_constraints, row_names
from safeopt.merge.filters.qp.filter import (
    ASSIST_HOLD,
    MERGE_PLAN,
    MODE_CORRECTED,
    MODE_EMERGENCY,
    MODE_PASSED,
    MODE_SOFT,
    QPSafetyFilter,
    QPStep,
    qp_assist_filter_factory,
    qp_filter_factory,
    qp_merge_filter_factory,
)
from safeopt.merge.filters.qp.plan import MergePlan, nearest_gap, plan_reference
from safeopt.merge.filters.qp.seek import SEEK_TARGETS, gap_seek_reference, lateral_hold
from safeopt.merge.filters.qp.soft import SoftQPResult, soft_qp

__all__ = [
    "ASSIST_HOLD",
    "MODE_CORRECTED",
    "MODE_EMERGENCY",
    "MODE_PASSED",
    "MERGE_PLAN",
    "MODE_SOFT",
    "MergePlan",
    "OTHERS",
    "ROW_NAMES",
    "SEEK_TARGETS",
    "SIDES",
    "QPConstraints",
    "QPFilterConfig",
    "QPSafetyFilter",
    "QPStep",
    "SoftQPResult",
    "build_constraints",
    "gap_seek_reference",
    "lateral_hold",
    "nearest_gap",
    "plan_reference",
    "qp_assist_filter_factory",
    "qp_filter_factory",
    "qp_merge_filter_factory",
    "row_names",
    "soft_qp",
]
