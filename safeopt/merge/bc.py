"""The behavioural-cloning network of the thesis (section 5.2.3): train, evaluate, save, load.

A fully connected network (default: 4 hidden layers of 64 units, ELU; linear output), MSE loss,
Adam with learning rate 1e-3, mapping the ten inputs of :mod:`safeopt.merge.features` to the
next-frame displacement (a_x, a_y) in ft/frame. Inputs and targets are standardised with the
training rows' mean and standard deviation (stored with the weights).

The split is BY MERGE (:func:`split_by_merge`, fixed seed): the published code split rows at
random, which puts frames of one vehicle on both sides and measures memorisation. Training keeps
the weights of the epoch with the lowest validation loss, and stops once ``patience`` epochs pass
without a lower one.

Training is deterministic on CPU (``torch.manual_seed``, a fixed number of threads, a
``numpy.random.Generator`` for the batch order). Torch is used only in this module: the returned
:class:`BCPolicy` evaluates the network in numpy, so the simulator never sees torch.

Saved files (:func:`save_bc`): ``bc_state.pt`` (the state dict; loaded with
``torch.load(..., weights_only=True)``) and ``bc_config.json`` (config, scaling, split, errors).
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle  # only for its exception type: torch.load(weights_only=True) raises it
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from safeopt.errors import DataError, ModelError
from safeopt.merge.data import Merge
from safeopt.merge.features import FEATURE_NAMES, TARGET_NAMES, training_rows
from safeopt.progress import heartbeat
from safeopt.progress import progress as report

__all__ = [
    "BCConfig",
    "MergeSplit",
    "BCPolicy",
    "BCResult",
    "split_by_merge",
    "train_bc",
    "action_errors",
    "save_bc",
    "load_bc",
    "STATE_FILE",
    "CONFIG_FILE",
]

STATE_FILE = "bc_state.pt"
CONFIG_FILE = "bc_config.json"


@dataclass(frozen=True)
class BCConfig:
    """Network and training options (defaults: the thesis's network).

    ``hidden``: widths of the hidden layers; ``activation``: "elu", "relu" or "tanh"; ``lr``: Adam's
    learning rate; ``epochs``; ``batch_size`` (rows per Adam step); ``fractions``: (train, validation,
    test) shares of the MERGES; ``seed``: split, initialisation and batch order; ``threads``: torch
    CPU threads (fixed for determinism); ``drop_outliers``: drop training rows with step_y >= 12 or
    step_x >= 0.09 ft/frame as the published code did (validation and test rows are never dropped);
    ``patience``: stop after this many epochs without a lower validation loss (None: run every epoch;
    the kept network is the best epoch's either way).
    """

    hidden: tuple[int, ...] = (64, 64, 64, 64)
    activation: str = "elu"
    lr: float = 1e-3
    epochs: int = 85
    batch_size: int = 256
    fractions: tuple[float, float, float] = (0.7, 0.15, 0.15)
    seed: int = 0
    threads: int = 1
    drop_outliers: bool = True
    patience: int | None = 15

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        object.__setattr__(self, "fractions", tuple(float(f) for f in self.fractions))
        if self.activation not in _ACTIVATIONS:
            raise ModelError(f"BCConfig.activation must be one of {sorted(_ACTIVATIONS)}, got {self.activation!r}")
        if not self.hidden or min(self.hidden) < 1:
            raise ModelError(f"BCConfig.hidden must be a non-empty tuple of positive widths, got {self.hidden}")
        if len(self.fractions) != 3 or min(self.fractions) <= 0 or abs(sum(self.fractions) - 1.0) > 1e-9:
            raise ModelError(f"BCConfig.fractions must be three positive shares summing to 1, got {self.fractions}")
        if self.epochs < 1 or self.batch_size < 1 or self.threads < 1 or not 0 < self.lr < np.inf:
            raise ModelError("BCConfig.epochs, batch_size and threads must be >= 1 and lr a finite number > 0, got "
                             f"epochs={self.epochs}, batch_size={self.batch_size}, threads={self.threads}, "
                             f"lr={self.lr}")
        if self.patience is not None and (isinstance(self.patience, bool) or int(self.patience) != self.patience
                                          or self.patience < 1):
            raise ModelError(f"BCConfig.patience must be None or an integer >= 1 (epochs), got {self.patience!r}")


_ACTIVATIONS = ("elu", "relu", "tanh")


@dataclass(frozen=True)
class MergeSplit:
    """Merge ids on each side of the split (disjoint; together every merge given)."""

    train: tuple[str, ...]
    validation: tuple[str, ...]
    test: tuple[str, ...]


def split_by_merge(merge_ids: Sequence[str], *, fractions=(0.7, 0.15, 0.15), seed: int = 0) -> MergeSplit:
    """Split merges (not rows) into train / validation / test with a seeded permutation.

    The ids are sorted first, so the split depends only on the set of ids and the seed.
    """
    fractions = tuple(float(f) for f in fractions)
    if len(fractions) != 3 or not min(fractions) > 0 or abs(sum(fractions) - 1.0) > 1e-9:
        raise ModelError(f"split_by_merge: fractions must be three positive shares summing to 1, got {fractions}")
    ids = sorted(set(merge_ids))
    if len(ids) != len(merge_ids):
        raise ModelError("split_by_merge: merge ids must be unique")
    if len(ids) < 3:
        raise ModelError(f"split_by_merge needs at least 3 merges, got {len(ids)}")
    perm = np.random.default_rng(seed).permutation(len(ids))
    n_train = max(1, int(round(fractions[0] * len(ids))))
    n_val = max(1, int(round(fractions[1] * len(ids))))
    n_train = min(n_train, len(ids) - n_val - 1)
    pick = [ids[i] for i in perm]
    return MergeSplit(
        train=tuple(sorted(pick[:n_train])),
        validation=tuple(sorted(pick[n_train:n_train + n_val])),
        test=tuple(sorted(pick[n_train + n_val:])),
    )


def _activation(name: str, x: np.ndarray) -> np.ndarray:
    if name == "elu":
        return np.where(x > 0, x, np.expm1(np.minimum(x, 0.0)))
    if name == "relu":
        return np.maximum(x, 0.0)
    return np.tanh(x)


@dataclass(frozen=True, eq=False)
class BCPolicy:
    """The trained network as a numpy callable ``policy(features (n, 10)) -> (n, 2)`` ft/frame.

    ``weights``/``biases``: per layer, (in, out) and (out,) arrays; ``x_mean``/``x_std`` (10,) and
    ``y_mean``/``y_std`` (2,) the standardisation.
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    x_mean: np.ndarray
    x_std: np.ndarray
    y_mean: np.ndarray
    y_std: np.ndarray
    activation: str = "elu"
    name: str = "bc"

    def __post_init__(self) -> None:
        _check_network(self)

    def __call__(self, features: np.ndarray) -> np.ndarray:
        z = np.asarray(features, float)
        if z.ndim != 2 or z.shape[1] != self.x_mean.shape[0]:
            raise ModelError(f"BCPolicy expects features of shape (n, {self.x_mean.shape[0]}), got {z.shape}")
        bad = ~np.isfinite(z).all(axis=1)
        if bad.any():  # the network was trained on finite rows only; NaN in would be NaN out
            i = int(np.flatnonzero(bad)[0])
            raise ModelError(f"BCPolicy got a non-finite feature row {i} ({z[i].tolist()}); features must be finite")
        z = (z - self.x_mean) / self.x_std
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            z = z @ w + b
            if k < len(self.weights) - 1:
                z = _activation(self.activation, z)
        return z * self.y_std + self.y_mean


def _check_network(p: BCPolicy) -> None:
    """Shapes chain, every number finite, standard deviations > 0 (else the policy returns NaN)."""
    if p.activation not in _ACTIVATIONS:
        raise ModelError(f"BCPolicy.activation must be one of {list(_ACTIVATIONS)}, got {p.activation!r}")
    if len(p.weights) != len(p.biases) or not p.weights:
        raise ModelError(f"BCPolicy needs one bias per weight matrix, got {len(p.weights)} weights and "
                         f"{len(p.biases)} biases")
    width = np.shape(p.x_mean)[0] if np.ndim(p.x_mean) == 1 else -1
    for k, (w, b) in enumerate(zip(p.weights, p.biases)):
        if np.ndim(w) != 2 or np.shape(w)[0] != width or np.shape(b) != (np.shape(w)[1],):
            raise ModelError(f"BCPolicy layer {k}: weight {np.shape(w)} and bias {np.shape(b)} do not chain from "
                             f"{width} inputs (expected ({width}, m) and (m,))")
        width = np.shape(w)[1]
    if np.shape(p.y_mean) != (width,) or np.shape(p.y_std) != (width,) or np.shape(p.x_std) != np.shape(p.x_mean):
        raise ModelError(f"BCPolicy scaling shapes x_mean {np.shape(p.x_mean)}, x_std {np.shape(p.x_std)}, y_mean "
                         f"{np.shape(p.y_mean)}, y_std {np.shape(p.y_std)} do not match the network")
    for k, (w, b) in enumerate(zip(p.weights, p.biases)):
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            raise ModelError(f"BCPolicy layer {k} has non-finite weights (NaN or inf); the network is damaged: "
                             "train it again")
    for name in ("x_mean", "x_std", "y_mean", "y_std"):
        v = np.asarray(getattr(p, name), float)
        if not np.all(np.isfinite(v)) or (name.endswith("std") and np.any(v <= 0)):
            raise ModelError(f"BCPolicy.{name} must be finite{' and > 0' if name.endswith('std') else ''}, "
                             f"got {v.tolist()}")


@dataclass(frozen=True, eq=False)
class BCResult:
    """A trained policy with its provenance.

    ``errors``: per split ("train", "validation", "test") and output ("step_x", "step_y"), the
    RMSE and MAE in ft/frame; ``history``: per-epoch training and validation loss (standardised
    MSE); ``best_epoch``; ``train_seconds``; ``state_dict``: the torch state dict (tensors).
    """

    policy: BCPolicy
    config: BCConfig
    split: MergeSplit
    errors: dict
    history: dict
    best_epoch: int
    train_seconds: float
    state_dict: dict = field(repr=False)


def _build_module(config: BCConfig, n_in: int, n_out: int):
    import torch

    act = {"elu": torch.nn.ELU, "relu": torch.nn.ReLU, "tanh": torch.nn.Tanh}[config.activation]
    layers, width = [], n_in
    for h in config.hidden:
        layers += [torch.nn.Linear(width, h), act()]
        width = h
    layers.append(torch.nn.Linear(width, n_out))
    return torch.nn.Sequential(*layers)


def _policy_from_state(state: dict, config: BCConfig, scaling: dict) -> BCPolicy:
    n_layers = len(config.hidden) + 1
    weights, biases = [], []
    for k in range(n_layers):
        idx = 2 * k  # Linear modules sit at even positions of the Sequential
        weights.append(np.asarray(state[f"{idx}.weight"].detach().cpu().numpy(), float).T.copy())
        biases.append(np.asarray(state[f"{idx}.bias"].detach().cpu().numpy(), float).copy())
    return BCPolicy(
        weights=tuple(weights), biases=tuple(biases),
        x_mean=np.asarray(scaling["x_mean"], float), x_std=np.asarray(scaling["x_std"], float),
        y_mean=np.asarray(scaling["y_mean"], float), y_std=np.asarray(scaling["y_std"], float),
        activation=config.activation,
    )


def action_errors(policy, X: np.ndarray, Y: np.ndarray) -> dict:
    """Per output (step_x, step_y): RMSE and MAE of ``policy(X)`` against ``Y``, ft/frame."""
    err = policy(X) - Y
    return {
        name: {"rmse": float(np.sqrt(np.mean(err[:, j] ** 2))), "mae": float(np.mean(np.abs(err[:, j])))}
        for j, name in enumerate(TARGET_NAMES)
    }


def _check_rows(X: np.ndarray, Y: np.ndarray, ids: Sequence[str], group: np.ndarray) -> None:
    """Every training row (features X (rows, 10), targets Y (rows, 2)) finite, else a ModelError naming its merge."""
    for what, arr in (("feature", X), ("target", Y)):
        if not np.all(np.isfinite(arr)):
            r = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
            raise ModelError(f"train_bc: a {what} row of merge {ids[group[r]]} is not finite ({arr[r].tolist()}); "
                             "check that merge's recorded values")


def train_bc(merges: Sequence[Merge], config: BCConfig = BCConfig(), *, progress: bool = False) -> BCResult:
    """Train the BC network on the training merges of a by-merge split; see the module docstring.

    Returns the policy of the epoch with the lowest validation loss and its errors on all three
    sides of the split (in ft/frame, every row of the validation and test merges).
    """
    # seconds on a busy machine: the torch import, then the feature rows of every merge
    with heartbeat("training BC: loading torch and building the rows", every_s=1.0, enabled=progress):
        import torch

        t0 = time.perf_counter()
        ids = [m.merge_id for m in merges]
        split = split_by_merge(ids, fractions=config.fractions, seed=config.seed)
        X, Y, group = training_rows(merges)
        _check_rows(X, Y, ids, group)
    train_ids, val_ids = set(split.train), set(split.validation)
    side = np.array([0 if i in train_ids else 1 if i in val_ids else 2 for i in ids])
    row_side = side[group]
    train = row_side == 0
    if config.drop_outliers:
        train &= ~((Y[:, 1] >= 12.0) | (Y[:, 0] >= 0.09))
    x_mean, x_std = X[train].mean(0), X[train].std(0)
    y_mean, y_std = Y[train].mean(0), Y[train].std(0)
    x_std = np.where(x_std > 0, x_std, 1.0)
    y_std = np.where(y_std > 0, y_std, 1.0)
    scaling = {"x_mean": x_mean.tolist(), "x_std": x_std.tolist(), "y_mean": y_mean.tolist(), "y_std": y_std.tolist()}

    prev_threads = torch.get_num_threads()
    torch.set_num_threads(config.threads)
    try:
        torch.manual_seed(config.seed)
        rng = np.random.default_rng(config.seed)
        module = _build_module(config, X.shape[1], Y.shape[1]).double()
        with heartbeat("training BC: preparing", enabled=progress):  # Adam's first use imports torch._dynamo
            opt = torch.optim.Adam(module.parameters(), lr=config.lr)
        xt = torch.from_numpy((X[train] - x_mean) / x_std)
        yt = torch.from_numpy((Y[train] - y_mean) / y_std)
        val = row_side == 1
        xv = torch.from_numpy((X[val] - x_mean) / x_std)
        yv = torch.from_numpy((Y[val] - y_mean) / y_std)
        history = {"train_loss": [], "validation_loss": []}
        best, best_epoch, best_state = np.inf, 0, None
        epochs = report(range(config.epochs), desc="training BC", unit="epoch") if progress else range(config.epochs)
        n = xt.shape[0]
        if progress:
            print(f"training BC: {n} rows of {int(train.size)} ({len(split.train)} training merges), batches of "
                  f"{config.batch_size}", file=sys.stderr, flush=True)
        for epoch in epochs:
            module.train()
            order = torch.from_numpy(rng.permutation(n))
            total = 0.0
            for s in range(0, n, config.batch_size):
                idx = order[s:s + config.batch_size]
                opt.zero_grad()
                loss = torch.mean((module(xt[idx]) - yt[idx]) ** 2)
                loss.backward()
                opt.step()
                total += float(loss.detach()) * idx.shape[0]
            module.eval()
            with torch.no_grad():
                v = float(torch.mean((module(xv) - yv) ** 2))
            history["train_loss"].append(total / n)
            history["validation_loss"].append(v)
            if not (np.isfinite(total) and np.isfinite(v)):
                raise ModelError(f"BC training diverged: at epoch {epoch + 1} the training loss is {total / n} and "
                                 f"the validation loss {v} (standardised MSE); lower BCConfig.lr (now "
                                 f"{config.lr:g}) or check the data for extreme values")
            if v < best:
                best, best_epoch = v, epoch + 1
                best_state = {k: t.detach().clone() for k, t in module.state_dict().items()}
            elif config.patience is not None and epoch + 1 - best_epoch >= config.patience:
                break  # no better validation loss for `patience` epochs: the best one is kept
    finally:
        torch.set_num_threads(prev_threads)

    policy = _policy_from_state(best_state, config, scaling)
    errors = {name: action_errors(policy, X[row_side == k], Y[row_side == k])
              for k, name in enumerate(("train", "validation", "test"))}
    return BCResult(
        policy=policy, config=config, split=split, errors=errors, history=history, best_epoch=best_epoch,
        train_seconds=time.perf_counter() - t0, state_dict=best_state,
    )


def save_bc(result: BCResult, folder: str | os.PathLike, *, data_checksums: dict | None = None) -> None:
    """Write ``bc_state.pt`` (state dict) and ``bc_config.json`` (config, scaling, split, errors, and the
    sha256 of ``bc_state.pt``, checked by :func:`load_bc`) atomically, the weights first."""
    import io

    import torch

    from safeopt.files import write_bytes_atomic

    folder = Path(folder)
    buf = io.BytesIO()
    torch.save(result.state_dict, buf)
    state = buf.getvalue()
    write_bytes_atomic(folder / STATE_FILE, state)
    meta = {
        "format": "safeopt-bc-1",
        "config": asdict(result.config),
        "features": list(FEATURE_NAMES),
        "targets": list(TARGET_NAMES),
        "scaling": {"x_mean": result.policy.x_mean.tolist(), "x_std": result.policy.x_std.tolist(),
                    "y_mean": result.policy.y_mean.tolist(), "y_std": result.policy.y_std.tolist()},
        "split": asdict(result.split),
        "errors_ft_per_frame": result.errors,
        "best_epoch": result.best_epoch,
        "train_seconds": result.train_seconds,
        "history": result.history,
        "data_checksums": data_checksums or {},
        "state_sha256": hashlib.sha256(state).hexdigest(),
    }
    write_bytes_atomic(folder / CONFIG_FILE, json.dumps(meta, indent=2).encode())


def _read_saved(folder: Path) -> tuple[dict, bytes]:
    """The config (a dict) and the weights' bytes, after checking the sha256 the config stores."""
    for name in (STATE_FILE, CONFIG_FILE):
        if not (folder / name).is_file():
            raise DataError(f"{folder / name}: missing; train the network with `safeopt merge --out {folder}`")
    try:
        meta = json.loads((folder / CONFIG_FILE).read_text(encoding="utf-8"))
        state = (folder / STATE_FILE).read_bytes()
    except (OSError, ValueError) as exc:  # ValueError: bad JSON or bad UTF-8
        raise DataError(f"{folder / CONFIG_FILE}: cannot be read ({exc}); {_RETRAIN}") from exc
    if not isinstance(meta, dict):
        raise DataError(f"{folder / CONFIG_FILE}: not a saved BC config (a JSON object); {_RETRAIN}")
    missing = [k for k in _SAVED_KEYS if k not in meta]
    if missing:
        raise DataError(f"{folder / CONFIG_FILE}: no {', '.join(repr(k) for k in missing)} (written by another "
                        f"version, or edited); {_RETRAIN}")
    if meta["features"] != list(FEATURE_NAMES):
        raise DataError(f"{folder / CONFIG_FILE}: features {meta['features']} differ from {list(FEATURE_NAMES)}")
    got = hashlib.sha256(state).hexdigest()
    if got != meta["state_sha256"]:
        raise DataError(f"{folder / STATE_FILE}: its sha256 {got} differs from the one in {CONFIG_FILE} "
                        f"({meta['state_sha256']}): the weights are damaged, truncated or from another run; "
                        f"{_RETRAIN}")
    return meta, state


_RETRAIN = "train it again (`safeopt merge --retrain`)"
#: Keys :func:`load_bc` needs in ``bc_config.json``.
_SAVED_KEYS = ("config", "features", "scaling", "split", "errors_ft_per_frame", "history", "best_epoch",
               "train_seconds", "state_sha256")


def load_bc(folder: str | os.PathLike) -> BCResult:
    """Load what :func:`save_bc` wrote (``torch.load(..., weights_only=True)``; no pickle).

    The weights must match the sha256 stored in the config, be finite and fit the configured
    network; the scaling must be finite with standard deviations > 0.

    Raises
    ------
    DataError
        If a file is missing, damaged or does not match its config (names the file and what is wrong).
    """
    import io

    import torch

    folder = Path(folder)
    meta, raw = _read_saved(folder)
    try:
        config = BCConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in dict(meta["config"]).items()})
        state = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
        policy = _policy_from_state(state, config, meta["scaling"])
        split = MergeSplit(**{k: tuple(v) for k, v in meta["split"].items()})
        result = BCResult(
            policy=policy, config=config, split=split, errors=meta["errors_ft_per_frame"], history=meta["history"],
            best_epoch=int(meta["best_epoch"]), train_seconds=float(meta["train_seconds"]), state_dict=state,
        )
    except (KeyError, TypeError, ValueError, AttributeError, RuntimeError, EOFError, pickle.UnpicklingError) as exc:
        # ModelError (a ValueError) included: non-finite weights, x_std <= 0, shapes that do not chain
        raise DataError(f"{folder}: cannot load the BC network ({type(exc).__name__}: {exc}); {_RETRAIN}") from exc
    return result
