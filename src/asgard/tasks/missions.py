"""Waypoint missions: a start point, a list of 3-D waypoints, a flight volume and a nominal flight time.

Generated missions are long enough for the paper's longest attack (Table 1: gain, up to 150 s) to fit inside
the nominal flight time, which is the path length flown at the velocity action's speed limit (0.25 m/s).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from asgard.errors import ConfigError, check_array, check_positive


@dataclass(frozen=True)
class Mission:
    """One mission, given by the user or generated."""

    name: str
    """Label used in records and plots."""
    start: tuple[float, float, float]
    """Start position, m."""
    waypoints: tuple[tuple[float, float, float], ...]
    """Waypoints in visiting order, m; the last one is the destination."""

    def __post_init__(self) -> None:
        check_array(f"Mission({self.name}).start", self.start, (3,))
        wps = check_array(f"Mission({self.name}).waypoints", self.waypoints, (None, 3))
        if wps.shape[0] == 0:
            raise ConfigError(f"Mission({self.name}).waypoints is empty; give at least one waypoint")
        if self.start[2] <= 0 or np.any(wps[:, 2] <= 0):
            raise ConfigError(f"Mission({self.name}): start and waypoints need z > 0 (above the ground), m")

    def path(self) -> np.ndarray:
        """(W + 1, 3) polyline through the start and the waypoints, m."""
        return np.vstack([np.asarray(self.start, float)[None], np.asarray(self.waypoints, float)])

    def length(self) -> float:
        """Path length, m."""
        return float(np.sum(np.linalg.norm(np.diff(self.path(), axis=0), axis=1)))


FIXED_LEG_M: float = 5.0
"""Longest leg of a fixed mission, m: its corners are joined by evenly spaced waypoints at most this far apart,
inside the 3-6 m legs the policies train on. Measured with 25 m legs (the corners alone): the goal offset g_t - p_t
lay far outside the training distribution, and every deployed student crashed into the ground on Fig. 4's
mission, two of them before the attack began, while flying 96-100 % of the random missions under the same attack."""


def _mission(name: str, start: Sequence[float], *corners: Sequence[float]) -> Mission:
    points = [np.asarray(start, float)] + [np.asarray(c, float) for c in corners]
    wps: list[tuple[float, ...]] = []
    for a, b in itertools.pairwise(points):
        k = max(1, math.ceil(float(np.linalg.norm(b - a)) / FIXED_LEG_M - 1e-9))
        wps += [tuple(float(v) for v in a + (b - a) * (i / k)) for i in range(1, k + 1)]
    return Mission(name, tuple(float(v) for v in start), tuple(wps))


FIXED_MISSIONS: dict[str, Mission] = {
    # the paper's trajectory figure (Fig. 4): fly straight ahead, then turn right (x forward, y left); the
    # corners are given, the waypoints between them are at most FIXED_LEG_M apart
    "straight-then-right": _mission("straight-then-right", (0, 0, 1), (25, 0, 1), (25, -25, 1)),
    "square": _mission("square", (0, 0, 1), (12, 0, 1), (12, 12, 1), (0, 12, 1), (0, 0, 1)),
    "climb-and-turn": _mission("climb-and-turn", (0, 0, 1), (15, 0, 3), (15, 15, 3), (30, 15, 1.5)),
    "zigzag": _mission("zigzag", (0, 0, 1.5), (10, 6, 1.5), (20, -6, 1.5), (30, 6, 1.5), (40, -6, 1.5)),
}
"""Named fixed missions for figures and tests."""


@dataclass(frozen=True)
class MissionConfig:
    """Random mission generator settings."""

    num_waypoints: int = 10
    """Waypoints per mission."""
    leg_length_m: tuple[float, float] = (3.0, 6.0)
    """Range of the horizontal distance between consecutive waypoints, m."""
    altitude_m: tuple[float, float] = (1.0, 3.0)
    """Range of the waypoints' altitude (also the start altitude is the lower bound), m."""
    max_turn_deg: float = 90.0
    """Largest heading change between consecutive legs, deg."""
    volume_margin_m: float = 5.0
    """The flight volume is the path's bounding box grown by this margin (and z in (0, top + margin]), m."""
    min_nominal_s: float = 160.0
    """A generated mission's nominal flight time must be at least this (room for a 150 s attack), s."""
    nominal_speed_mps: float = 0.25
    """Speed used for the nominal flight time (the velocity action's speed limit), m/s."""
    fixed: tuple[str, ...] = ()
    """If non-empty, cycle through these FIXED_MISSIONS names instead of generating missions."""

    def __post_init__(self) -> None:
        if not isinstance(self.num_waypoints, int) or self.num_waypoints < 1:
            raise ConfigError(f"MissionConfig.num_waypoints={self.num_waypoints!r} must be an integer >= 1")
        for name in ("leg_length_m", "altitude_m"):
            lo, hi = getattr(self, name)
            if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo <= hi):
                raise ConfigError(f"MissionConfig.{name}={(lo, hi)} must be finite with 0 < low <= high")
        check_positive("MissionConfig.max_turn_deg", self.max_turn_deg)
        check_positive("MissionConfig.volume_margin_m", self.volume_margin_m)
        check_positive("MissionConfig.min_nominal_s", self.min_nominal_s, allow_zero=True)
        check_positive("MissionConfig.nominal_speed_mps", self.nominal_speed_mps)
        for name in self.fixed:
            if name not in FIXED_MISSIONS:
                raise ConfigError(f"MissionConfig.fixed: unknown mission {name!r}; allowed {list(FIXED_MISSIONS)}")
        longest = self.num_waypoints * self.leg_length_m[1] / self.nominal_speed_mps
        if not self.fixed and longest < self.min_nominal_s:
            raise ConfigError(
                f"MissionConfig: the longest possible mission ({longest:.0f} s) is shorter than min_nominal_s="
                f"{self.min_nominal_s} s; raise num_waypoints or leg_length_m"
            )


@dataclass
class MissionBatch:
    """Missions of N envs as padded arrays (a shorter mission repeats its last waypoint)."""

    start: np.ndarray
    """(N, 3) start positions, m."""
    waypoints: np.ndarray
    """(N, W, 3) waypoints, m."""
    count: np.ndarray
    """(N,) number of real waypoints per mission."""
    volume_low: np.ndarray
    """(N, 3) lower corner of the flight volume, m."""
    volume_high: np.ndarray
    """(N, 3) upper corner of the flight volume, m."""
    nominal_s: np.ndarray
    """(N,) nominal flight time, s."""
    names: list[str]
    """Mission labels."""

    @classmethod
    def from_missions(cls, missions: Sequence[Mission], margin_m: float, speed_mps: float) -> MissionBatch:
        """Pack ``missions`` into arrays, with the flight volume grown by ``margin_m``."""
        w = max(len(m.waypoints) for m in missions)
        n = len(missions)
        wps = np.empty((n, w, 3))
        low, high = np.empty((n, 3)), np.empty((n, 3))
        for i, m in enumerate(missions):
            p = np.asarray(m.waypoints, float)
            wps[i, : len(p)] = p
            wps[i, len(p) :] = p[-1]
            path = m.path()
            low[i], high[i] = path.min(0) - margin_m, path.max(0) + margin_m
        low[:, 2] = 0.0
        return cls(
            start=np.array([m.start for m in missions], float),
            waypoints=wps,
            count=np.array([len(m.waypoints) for m in missions]),
            volume_low=low,
            volume_high=high,
            nominal_s=np.array([m.length() / speed_mps for m in missions]),
            names=[m.name for m in missions],
        )

    @classmethod
    def concat(cls, parts: Sequence[MissionBatch]) -> MissionBatch:
        """The missions of ``parts`` one after another (one batch of their total size).

        Raises:
            ConfigError: no parts, or parts with different numbers of waypoint slots.
        """
        if not parts:
            raise ConfigError("MissionBatch.concat: no parts")
        slots = {p.waypoints.shape[1] for p in parts}
        if len(slots) != 1:
            raise ConfigError(f"MissionBatch.concat: parts have {sorted(slots)} waypoint slots; they must agree")
        arrays = {name: np.concatenate([getattr(p, name) for p in parts])
                  for name in ("start", "waypoints", "count", "volume_low", "volume_high", "nominal_s")}
        return cls(**arrays, names=[name for p in parts for name in p.names])

    def set(self, mask: np.ndarray, other: MissionBatch) -> None:
        """Overwrite the envs selected by ``mask`` with ``other`` (which holds ``mask.sum()`` missions)."""
        idx = np.flatnonzero(mask)
        if other.waypoints.shape[1] != self.waypoints.shape[1]:
            raise ConfigError(
                f"missions have {other.waypoints.shape[1]} waypoint slots; this batch holds {self.waypoints.shape[1]}"
            )
        for name in ("start", "waypoints", "count", "volume_low", "volume_high", "nominal_s"):
            getattr(self, name)[idx] = getattr(other, name)
        for j, i in enumerate(idx):
            self.names[i] = other.names[j]


class MissionGenerator:
    """Seeded source of missions: random paths, or the configured fixed ones in turn."""

    def __init__(self, config: MissionConfig | None = None, missions: Sequence[Mission] | None = None) -> None:
        self.config = config or MissionConfig()
        self.explicit = list(missions) if missions else [FIXED_MISSIONS[n] for n in self.config.fixed]
        self._next = 0

    @property
    def slots(self) -> int:
        """Waypoint slots of every batch this generator makes."""
        if self.explicit:
            return max(len(m.waypoints) for m in self.explicit)
        return self.config.num_waypoints

    def sample(self, rng: np.random.Generator, n: int) -> MissionBatch:
        """``n`` missions: the explicit list in turn, or random ones drawn from ``rng``."""
        cfg = self.config
        if self.explicit:
            picks = [self.explicit[(self._next + i) % len(self.explicit)] for i in range(n)]
            self._next = (self._next + n) % len(self.explicit)
            batch = MissionBatch.from_missions(picks, cfg.volume_margin_m, cfg.nominal_speed_mps)
            if batch.waypoints.shape[1] < self.slots:  # pad to the generator's width
                pad = np.repeat(batch.waypoints[:, -1:], self.slots - batch.waypoints.shape[1], axis=1)
                batch.waypoints = np.concatenate([batch.waypoints, pad], axis=1)
            return batch
        return MissionBatch.from_missions([self._random(rng) for _ in range(n)], cfg.volume_margin_m,
                                          cfg.nominal_speed_mps)

    def _random(self, rng: np.random.Generator) -> Mission:
        cfg = self.config
        for _ in range(100):
            start = np.array([0.0, 0.0, cfg.altitude_m[0]])
            heading = rng.uniform(-np.pi, np.pi)
            pts, p = [], start
            for k in range(cfg.num_waypoints):
                if k:
                    heading += rng.uniform(-1, 1) * np.deg2rad(cfg.max_turn_deg)
                leg = rng.uniform(*cfg.leg_length_m)
                p = np.array([p[0] + leg * np.cos(heading), p[1] + leg * np.sin(heading), rng.uniform(*cfg.altitude_m)])
                pts.append(p)
            m = Mission("random", tuple(start), tuple(tuple(q) for q in pts))
            if m.length() / cfg.nominal_speed_mps >= cfg.min_nominal_s:
                return m
        raise ConfigError("MissionConfig: could not draw a mission with nominal time >= min_nominal_s in 100 tries")
