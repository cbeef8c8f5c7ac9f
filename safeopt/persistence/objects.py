"""Save and load MDPs, demonstrations, policies and tabular results (LP and imitation results).

Every object is one ``.npz`` file (:mod:`safeopt.persistence.archive`): its arrays stored as arrays,
its scalars, strings and certificates in the JSON header, all covered by a sha256 checksum that is
verified on load. Only the classes listed in :data:`RESULT_CLASSES` are rebuilt from a file, by name;
nothing is unpickled.

========================  ===============================  =====================================
object                    saved as kind                    arrays
========================  ===============================  =====================================
:class:`~safeopt.mdp.MDP`  ``"mdp"``                        ``P_data, P_indices, P_indptr, R, d0,
                                                            terminal`` (``P`` as CSR, ``(S*A, S)``)
list of ``Trajectory``    ``"demonstrations"``             ``states, actions`` (concatenated),
                                                            ``lengths``, ``terminated``,
                                                            ``truncated`` (one entry per episode)
policy ``(S,)``/``(S, A)``  ``"policy"``                     ``policy``
a result dataclass        ``"result"``                     its array fields, nested by ``.``
========================  ===============================  =====================================
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from safeopt.errors import DataError, ModelError, SafeoptError
from safeopt.persistence.archive import read_archive, write_archive

__all__ = ["RESULT_CLASSES", "save", "load", "load_mdp", "load_demonstrations", "load_policy", "load_result"]


def _result_classes() -> dict[str, type]:
    from safeopt.imitation.causal_entropy import GAILResult, MCEResult
    from safeopt.imitation.results import (
        ImitationResult,
        L1Result,
        LPALResult,
        MaxEntResult,
        MaxMarginResult,
        TabularBCResult,
    )
    from safeopt.mdp.lp import MDPLPResult
    from safeopt.mdp.planning import PlanningResult
    from safeopt.solvers.certification import Certificate
    from safeopt.solvers.lp import LPSolution

    classes = (MDPLPResult, LPSolution, Certificate, PlanningResult, ImitationResult, L1Result, LPALResult,
               MaxMarginResult, MaxEntResult, TabularBCResult, MCEResult, GAILResult)
    return {c.__name__: c for c in classes}


#: Names of the result classes that :func:`load` rebuilds (filled on first use).
RESULT_CLASSES: tuple[str, ...] = ("MDPLPResult", "LPSolution", "Certificate", "PlanningResult", "ImitationResult",
                                   "L1Result", "LPALResult", "MaxMarginResult", "MaxEntResult", "TabularBCResult",
                                   "MCEResult", "GAILResult")


# ---------------------------------------------------------------------- encoding of dataclass results
def _encode(obj, prefix: str, arrays: dict) -> dict:
    """JSON description of the dataclass ``obj``; its arrays go into ``arrays`` under ``prefix + name``."""
    spec = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        key = prefix + f.name
        if isinstance(v, np.ndarray):
            arrays[key] = v
            spec[f.name] = {"t": "array"}
        elif dataclasses.is_dataclass(v) and type(v).__name__ in RESULT_CLASSES:
            spec[f.name] = {"t": "object", "class": type(v).__name__, "fields": _encode(v, key + ".", arrays)}
        elif isinstance(v, tuple) and v and all(dataclasses.is_dataclass(i) and type(i).__name__ in RESULT_CLASSES
                                                for i in v):  # e.g. the certificates of an imitation result
            spec[f.name] = {"t": "objects", "items": [{"class": type(i).__name__,
                                                       "fields": _encode(i, f"{key}.{k}.", arrays)}
                                                      for k, i in enumerate(v)]}
        elif isinstance(v, tuple):
            spec[f.name] = {"t": "tuple", "v": list(v)}
        else:
            spec[f.name] = {"t": "json", "v": v}
    return spec


def _decode(cls_name: str, spec: dict, prefix: str, arrays: dict, classes: dict):
    if cls_name not in classes:
        raise DataError(f"unknown result class {cls_name!r}; safeopt loads {', '.join(RESULT_CLASSES)}.")
    kwargs = {}
    for name, item in spec.items():
        key = prefix + name
        t = item.get("t")
        if t == "array":
            if key not in arrays:
                raise DataError(f"array {key!r} is missing")
            kwargs[name] = arrays[key]
        elif t == "object":
            kwargs[name] = _decode(item["class"], item["fields"], key + ".", arrays, classes)
        elif t == "objects":
            kwargs[name] = tuple(_decode(i["class"], i["fields"], f"{key}.{k}.", arrays, classes)
                                 for k, i in enumerate(item["items"]))
        elif t == "tuple":
            kwargs[name] = tuple(item["v"])
        else:
            kwargs[name] = item["v"]
    return classes[cls_name](**kwargs)


# ---------------------------------------------------------------------- save
def save(path: str | os.PathLike, obj) -> Path:
    """Save ``obj`` to ``path`` (``.npz``, added if missing) with a checksum, atomically.

    Parameters
    ----------
    path:
        Destination file; an existing file is replaced only once the new one is complete.
    obj:
        An :class:`~safeopt.mdp.MDP`; a :class:`~safeopt.imitation.Trajectory` or a list of them
        (demonstrations); a policy (deterministic ``(S,)`` integer array or stochastic ``(S, A)`` /
        time-dependent ``(T, S, A)`` array); or a result (:data:`RESULT_CLASSES`, for example the
        ``MDPLPResult`` of :func:`~safeopt.mdp.solve_dual_lp` or any imitation result).

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    DataError
        For an object of another type, or an empty list of demonstrations.
    """
    from safeopt.imitation.trajectories import Trajectory
    from safeopt.mdp.model import MDP

    if isinstance(obj, MDP):
        P = obj.P
        arrays = {"P_data": P.data, "P_indices": P.indices, "P_indptr": P.indptr, "R": obj.R, "d0": obj.d0,
                  "terminal": obj.terminal}
        return write_archive(path, "mdp", {"gamma": obj.gamma, "n_states": obj.n_states,
                                           "n_actions": obj.n_actions}, arrays)
    if isinstance(obj, Trajectory):
        obj = [obj]
    if isinstance(obj, (list, tuple)) and obj and all(isinstance(t, Trajectory) for t in obj):
        arrays = {"states": np.concatenate([t.states for t in obj]),
                  "actions": np.concatenate([t.actions for t in obj]),
                  "lengths": np.array([len(t) for t in obj], dtype=np.int64),
                  "terminated": np.array([t.terminated for t in obj]),
                  "truncated": np.array([t.truncated for t in obj])}
        return write_archive(path, "demonstrations", {"n_episodes": len(obj)}, arrays)
    if isinstance(obj, np.ndarray) and obj.dtype.kind in "biuf" and 1 <= obj.ndim <= 3:
        return write_archive(path, "policy", {"shape": list(obj.shape)}, {"policy": obj})
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type) and type(obj).__name__ in RESULT_CLASSES:
        arrays: dict = {}
        spec = _encode(obj, "", arrays)
        return write_archive(path, "result", {"class": type(obj).__name__, "fields": spec}, arrays)
    raise DataError(
        f"cannot save a {type(obj).__name__}: safeopt saves an MDP, demonstrations (Trajectory or a list of "
        f"them), a policy (numpy array) or a result ({', '.join(RESULT_CLASSES)})."
    )


# ---------------------------------------------------------------------- load
def load(path: str | os.PathLike):
    """Load whatever :func:`save` wrote to ``path``: an MDP, a list of Trajectory, a policy array or a result.

    Raises
    ------
    DataError
        The file is missing, damaged, fails its checksum, or its content is not a valid object (the
        message names the file and what is wrong).
    """
    path = Path(path)
    kind, meta, arrays = read_archive(path)
    try:
        return _build(kind, meta, arrays)
    except DataError as exc:
        raise DataError(f"{path}: {exc}") from exc
    except (SafeoptError, KeyError, TypeError, ValueError) as exc:
        raise DataError(f"{path}: its {kind} is not valid ({type(exc).__name__}: {exc}).") from exc


def _build(kind: str, meta: dict, arrays: dict):
    from safeopt.imitation.trajectories import Trajectory
    from safeopt.mdp.model import MDP

    if kind == "mdp":
        S, A = int(meta["n_states"]), int(meta["n_actions"])
        P = sp.csr_matrix((arrays["P_data"], arrays["P_indices"], arrays["P_indptr"]), shape=(S * A, S))
        return MDP(P, arrays["R"], arrays["d0"], float(meta["gamma"]), arrays["terminal"])
    if kind == "demonstrations":
        lengths = arrays["lengths"]
        if lengths.sum() != arrays["actions"].size or lengths.sum() + lengths.size != arrays["states"].size:
            raise DataError("the episode lengths do not match the stored states and actions")
        s_end = np.cumsum(lengths + 1)
        a_end = np.cumsum(lengths)
        return [Trajectory(arrays["states"][e - n - 1:e], arrays["actions"][f - n:f], bool(te), bool(tr))
                for n, e, f, te, tr in zip(lengths, s_end, a_end, arrays["terminated"], arrays["truncated"])]
    if kind == "policy":
        return arrays["policy"]
    if kind == "result":
        return _decode(meta["class"], meta["fields"], "", arrays, _result_classes())
    raise DataError(f"unknown kind {kind!r} (this safeopt loads mdp, demonstrations, policy, result)")


def _load_kind(path, kind: str, what: str):
    path = Path(path)
    read_kind = read_archive(path)[0]
    if read_kind != kind:
        raise DataError(f"{path}: holds a {read_kind}, not {what}; save {what} with safeopt.persistence.save.")
    return load(path)


def load_mdp(path: str | os.PathLike):
    """The :class:`~safeopt.mdp.MDP` saved at ``path`` (validated again on load); :class:`DataError`
    if the file holds something else, is damaged or fails its checksum."""
    return _load_kind(path, "mdp", "an MDP")


def load_demonstrations(path: str | os.PathLike, mdp=None) -> list:
    """The list of :class:`~safeopt.imitation.Trajectory` saved at ``path``.

    ``mdp``: when given, the demonstrations are checked against it
    (:func:`~safeopt.imitation.check_trajectories`), and a mismatch is a :class:`DataError` naming the file.
    """
    from safeopt.imitation.trajectories import check_trajectories

    trajs = _load_kind(path, "demonstrations", "demonstrations")
    if mdp is not None:
        try:
            check_trajectories(mdp, trajs)
        except DataError as exc:
            raise DataError(f"{path}: the demonstrations do not fit the MDP: {exc}") from exc
    return trajs


def load_policy(path: str | os.PathLike, mdp=None) -> np.ndarray:
    """The policy array saved at ``path``; with ``mdp``, validated against it (stationary policies:
    ``mdp.as_stochastic_policy``), a mismatch being a :class:`DataError` naming the file."""
    pi = _load_kind(path, "policy", "a policy")
    if mdp is not None and pi.ndim <= 2:
        try:
            mdp.as_stochastic_policy(pi)
        except ModelError as exc:
            raise DataError(f"{path}: the policy does not fit the MDP: {exc}") from exc
    return pi


def load_result(path: str | os.PathLike):
    """The result dataclass saved at ``path`` (one of :data:`RESULT_CLASSES`)."""
    return _load_kind(path, "result", "a result")
