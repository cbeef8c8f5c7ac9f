"""The safety filters known by name (``safeopt merge --filters NAME``): name -> "module:factory".

A factory takes no argument and returns a fresh filter; the module is imported only when its filter
is asked for (the predictive filter imports casadi). A new filter is registered by adding its name here.
A filter of a user's own needs no registration: ``make_filter("package.module:Factory")`` (and
``safeopt merge --filter package.module:Factory``) imports it the same way; :func:`resolve` does the
same for any ``"module:attr"`` string (``safeopt merge --policy module:callable``).
"""

from __future__ import annotations

import importlib

from safeopt.errors import ModelError

__all__ = ["FILTERS", "DEFAULT_FILTERS", "make_filter", "resolve"]

#: name -> "module:factory" (a factory takes no argument and returns a SafetyFilter).
FILTERS = {
    "rule": "safeopt.merge.filters.rule:RuleBasedFilter",
    "qp": "safeopt.merge.filters.qp:qp_filter_factory",
    "qp-assist": "safeopt.merge.filters.qp:qp_assist_filter_factory",
    "qp-merge": "safeopt.merge.filters.qp:qp_merge_filter_factory",
    "predictive": "safeopt.merge.filters.predictive:predictive_filter_factory",
}
#: The filters compared by default (``safeopt merge`` and the merge stage of ``safeopt reproduce``).
#: qp-merge took qp-assist's place (``--filters qp-assist`` runs it): with both, the default run exceeded two
#: minutes of CPU (docs/qp_filter.md section 9b).
DEFAULT_FILTERS = ("rule", "qp", "qp-merge")


def resolve(spec: str, *, what: str = "object"):
    """The attribute ``attr`` of module ``module`` named by ``spec = "module:attr"`` (``attr`` may be
    dotted); :class:`~safeopt.errors.ModelError` naming the part that is wrong otherwise."""
    if not isinstance(spec, str) or spec.count(":") != 1 or not all(spec.split(":")):
        raise ModelError(f"a {what} is given as 'package.module:name' (one colon, e.g. 'my_filters:MyFilter'), "
                         f"got {spec!r}")
    module_name, attr = spec.split(":")
    try:
        obj = importlib.import_module(module_name)
    except ImportError as exc:
        raise ModelError(f"cannot import module {module_name!r} for the {what} {spec!r} ({exc}); is it on "
                         "PYTHONPATH or installed?") from exc
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ModelError(f"module {module_name!r} has no attribute {attr!r} (the {what} {spec!r}); "
                             f"check the name after the colon")
        obj = getattr(obj, part)
    return obj


def make_filter(name: str):
    """A fresh filter for a registered ``name`` or a ``"module:Factory"`` string (a class or a function
    of no argument); :class:`~safeopt.errors.ModelError` for an unknown name or a factory that fails."""
    if ":" in str(name):
        factory = resolve(name, what="safety filter factory")
        if not callable(factory):
            raise ModelError(f"the safety filter factory {name!r} is not callable; give a class or a function "
                             "of no argument that returns a filter")
        try:
            return factory()
        except TypeError as exc:
            raise ModelError(f"the safety filter factory {name!r} must be callable with no argument ({exc})") \
                from exc
    if name not in FILTERS:
        raise ModelError(f"unknown safety filter {name!r}; the registered ones are {', '.join(FILTERS)}, or give "
                         "your own as 'package.module:Factory'")
    module, factory = FILTERS[name].split(":")
    return getattr(importlib.import_module(module), factory)()
