"""The NGSIM merge as a ``gymnasium.Env``: one episode is one recorded merge, in replayed or closed traffic.

:class:`MergeEnv` steps the simulator's own loop (:class:`safeopt.merge.sim.ClosedLoop`, the step
:func:`~safeopt.merge.sim.simulate` runs for all merges at once) over a world of one episode, so an
agent in the environment meets exactly what ``safeopt merge`` simulates. Units: ft, ft/frame, frames
of 0.1 s.

Observation (``observation=``):

- ``"features"``: the (10,) BC features (:data:`safeopt.merge.features.FEATURE_NAMES`), what the
  behavioural-cloning policy sees;
- ``"nearby"``: those 10, then ``scene_size`` (default 8) blocks of 7 for the filter's nearby
  vehicles, closest first: ``(x - ego x, y - ego y, vx, vy, length, width, present)`` (ft, ft/frame,
  present 1.0 or 0.0; absent slots all 0), shape ``(10 + 7 * scene_size,)``.

Action: the ego's (2,) displacement over the next frame, ``(a_x, a_y)`` ft/frame (lateral, along the
road). Any finite action is accepted; like every policy of the simulator it is held to the vehicle
limits (:mod:`safeopt.merge.world.limits`) before the ego moves. ``action_space`` is the box of the
limits' speeds.

Reward: :data:`STEP_REWARD` per step, plus at the end :data:`END_REWARD` of the outcome (merged +1,
gore -1, collision -10, unresolved 0); ``rewards=`` replaces any of them.

Ends: ``terminated`` when the ego merged, collided or reached the gore (outcomes ``merged``,
``collided``, ``failed``); ``truncated`` when the episode is ``unresolved`` (replay: the recording
stops; closed: the time limit). ``info`` at every step: ``t`` (state), ``distance_ft`` (the ego's
smallest box distance to a nearby vehicle now, inf with none), ``saturated`` (the limits changed the
action); at the end also ``outcome``, ``reason`` and ``metrics``: the episode's row of
:func:`safeopt.merge.metrics.episode_metrics` (``min_distance_ft``, ``min_ttc_s``, ``unsafe_distance``, ...).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace

import gymnasium as gym
import numpy as np

from safeopt.errors import ModelError
from safeopt.merge.data import Merge
from safeopt.merge.geometry import box_distance
from safeopt.merge.metrics import episode_metrics
from safeopt.merge.scene import STATUS_PASSED, FilterOutput, Scene
from safeopt.merge.sim import ClosedLoop, SimConfig
from safeopt.merge.world.tracks import Tracks, build_tracks
from safeopt.merge.world.traffic import TRAFFIC_MODES, WorldConfig, episode_world

__all__ = ["MergeEnv", "STEP_REWARD", "END_REWARD", "OBSERVATIONS", "NEARBY_FIELDS"]

#: Reward of every step.
STEP_REWARD = 0.0
#: Reward added at the end, by outcome.
END_REWARD: Mapping[str, float] = {"merged": 1.0, "failed": -1.0, "collided": -10.0, "unresolved": 0.0}
OBSERVATIONS: tuple[str, ...] = ("features", "nearby")
#: The 7 numbers of each nearby vehicle in the ``"nearby"`` observation.
NEARBY_FIELDS: tuple[str, ...] = ("dx", "dy", "vx", "vy", "length", "width", "present")


class MergeEnv(gym.Env):
    """One recorded merge per episode (see the module docstring).

    ``merges``: the loaded merges (every car of their files is in the world, as in ``safeopt merge``);
    ``merge_id``: the merge of every episode, else each ``reset`` draws one uniformly from
    ``draw_from`` (default every merge; e.g. ``split.test`` of :func:`safeopt.merge.bc.split_by_merge`)
    with the environment's seeded generator; ``reset(options={"merge_id": id})`` picks one for that
    episode. ``traffic`` in ``("replay", "closed")``; ``world``, ``sim``: the simulator's options (as in
    :func:`safeopt.experiments.merge.run_comparison`); ``tracks``: prebuilt ``build_tracks(merges)``.
    """

    metadata = {"render_modes": []}

    def __init__(self, merges: Sequence[Merge], *, merge_id: str | None = None,
                 draw_from: Sequence[str] | None = None, traffic: str = "replay", observation: str = "features",
                 world: WorldConfig | None = None, sim: SimConfig | None = None, tracks: Tracks | None = None,
                 rewards: Mapping[str, float] | None = None) -> None:
        if not merges:
            raise ModelError("MergeEnv needs at least one merge; load them with safeopt.merge.data.load_merges")
        if traffic not in TRAFFIC_MODES:
            raise ModelError(f"MergeEnv traffic must be one of {', '.join(TRAFFIC_MODES)}, got {traffic!r}")
        if observation not in OBSERVATIONS:
            raise ModelError(f"MergeEnv observation must be one of {', '.join(OBSERVATIONS)}, got {observation!r}")
        self.merges = list(merges)
        self._ids = [m.merge_id for m in self.merges]
        pool = [merge_id] if merge_id is not None else list(draw_from) if draw_from is not None else self._ids
        self._check_ids(pool)
        if not pool:
            raise ModelError("MergeEnv draw_from is empty; give at least one merge id")
        self.pool = tuple(pool)
        self.traffic, self.observation = traffic, observation
        self.world_config = replace(world or WorldConfig(), traffic=traffic)
        self.sim = sim or SimConfig()
        self.tracks = tracks if tracks is not None else build_tracks(self.merges)
        self.rewards = {"step": STEP_REWARD, **END_REWARD, **dict(rewards or {})}
        unknown = set(self.rewards) - {"step", *END_REWARD}
        if unknown:
            raise ModelError(f"MergeEnv rewards: unknown keys {sorted(unknown)}; use 'step' and the outcomes "
                             f"{', '.join(END_REWARD)}")
        k = self.sim.scene_size
        size = 10 if observation == "features" else 10 + len(NEARBY_FIELDS) * k
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float64)
        pf = self.sim.limits.per_frame()
        self.action_space = gym.spaces.Box(np.array([-pf["lateral_speed"], 0.0]),
                                           np.array([pf["lateral_speed"], pf["max_speed"]]), dtype=np.float64)
        self._worlds: dict[int, object] = {}
        self.loop: ClosedLoop | None = None
        self.scene: Scene | None = None
        self._decision = None
        self._obs = None

    def _check_ids(self, ids) -> None:
        unknown = [i for i in ids if i not in self._ids]
        if unknown:
            raise ModelError(f"MergeEnv: unknown merge ids {unknown[:5]}; the merges given are "
                             f"{', '.join(self._ids[:5])}{', ...' if len(self._ids) > 5 else ''}")

    @property
    def merge_id(self) -> str | None:
        """The merge of the current episode (None before the first reset)."""
        return None if self.loop is None else self.loop.world.merge_ids[0]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        chosen = (options or {}).get("merge_id")
        if chosen is None:
            chosen = self.pool[int(self.np_random.integers(len(self.pool)))]
        self._check_ids([chosen])
        i = self._ids.index(chosen)
        if i not in self._worlds:
            self._worlds[i] = episode_world(self.tracks, self.merges, self.world_config, merge_index=[i])
        self.loop = ClosedLoop(self._worlds[i], config=self.sim, idm=self.world_config.idm, human=False)
        self._decision = None
        obs, info = self._observe()
        return obs, info

    def _observe(self):
        scene, feats, _ = self.loop.observe()
        self.scene = scene
        obs = feats[0] if self.observation == "features" else np.concatenate([feats[0], _nearby(scene)])
        d = box_distance(scene.ego.as_column(), scene.nearby)[0]
        self._obs = np.asarray(obs, dtype=np.float64)
        return self._obs.copy(), {"t": self.loop.t, "distance_ft": float(d.min()) if d.size else float("inf")}

    def record_filter(self, a_bc, output: FilterOutput) -> None:
        """Record, for the next :meth:`step`, that its action is a filter's ``output`` of the policy's
        (1, 2) ``a_bc`` (what :class:`~safeopt.envs.merge_wrappers.SafetyFilterWrapper` does), so the
        episode's metrics count the interventions as ``safeopt merge`` does."""
        self._decision = (np.asarray(a_bc, float).reshape(1, 2), output)

    def step(self, action):
        if self.loop is None:
            raise ModelError("MergeEnv.step before reset(); call env.reset() first")
        if self.loop.done:
            raise ModelError("MergeEnv.step after the episode ended; call env.reset() to start the next one")
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ModelError(f"MergeEnv action must be a finite (a_x, a_y) pair in ft/frame, got {action!r}")
        a = a[None, :]
        if self._decision is None:
            a_bc, status, modified, correction = a, np.full(1, STATUS_PASSED, np.int8), np.zeros(1, bool), np.zeros(1)
        else:
            a_bc, out = self._decision
            status, modified, correction = out.status, out.modified, out.correction
        self._decision = None
        t = self.loop.t
        self.loop.apply(a, a_bc, status, modified, correction)
        saturated = bool(self.loop.rec.saturated[0, t])
        if self.loop.done:  # the horizon: nothing more to observe
            obs, info = self._obs.copy(), {"t": self.loop.t, "distance_ft": float("inf")}
        else:
            obs, info = self._observe()
        info["saturated"] = saturated
        reward = self.rewards["step"]
        if not self.loop.done:
            return obs, reward, False, False, info
        outcome = str(self.loop.rec.outcome[0]) or "unresolved"
        rec = self.loop.finish()
        ro = rec.rollout(policy="agent", filter="", wall_seconds=0.0)
        info.update(outcome=outcome, reason=str(ro.reason[0]), metrics=episode_metrics(ro).iloc[0].to_dict())
        reward += self.rewards[outcome]
        return obs, reward, outcome != "unresolved", outcome == "unresolved", info


def _nearby(scene: Scene) -> np.ndarray:
    """(7 k,) the nearby block of the ``"nearby"`` observation for the one episode of ``scene``."""
    nb, ego = scene.nearby, scene.ego
    p = nb.present[0]
    cols = [nb.x[0] - ego.x[0], nb.y[0] - ego.y[0], nb.vx[0], nb.vy[0], nb.length[0], nb.width[0],
            np.ones_like(nb.x[0])]
    block = np.stack([np.where(p, c, 0.0) for c in cols], axis=1)
    return block.reshape(-1)
